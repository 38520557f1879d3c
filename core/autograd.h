// Reverse-mode autograd, on one screen.
//
// Every op whose inputs require grad records a Node on its output: the node keeps one Edge per
// input (the input's own node, or the input itself when it is a leaf) and a backward closure that
// maps the gradient of the output to the gradients of the inputs. Whatever the closure captured
// (saved tensors) is released once it has run, unless the graph is retained. backward() walks the
// nodes in reverse topological order, sums the gradients that meet at one node or leaf, and
// accumulates into the leaves' .grad() (so two backward calls add up). A leaf's first gradient is
// kept as it is when nothing else holds it (a weight's dW), and copied otherwise: a .grad never
// aliases another tensor.
//
// Writing an op:
//   Tensor out = ...;                         // computed by a raw kernel
//   record("mul", out, {a, b}, [a, b](const Tensor& g, const Needs& needs) {
//     return Grads{needs[0] ? mul(g, b) : Tensor(), needs[1] ? mul(g, a) : Tensor()};
//   });
// The closure runs with grad mode off, so the ops it calls record nothing.
//
// In-place writes: record() notes the version of the storage of every input and of the output
// (core/storage.h), and backward refuses to run a closure when one of them was written in place
// since (fill_, copy_, add_, mul_ on the tensor or on any view of it, a detach() included): the
// closure may have saved that tensor, and would compute a wrong gradient from the new values. The
// check is on every input, saved or not, so it is stricter than PyTorch's for ops such as add that
// save nothing; write into a clone() to keep a graph usable.
#pragma once

#include <functional>
#include <memory>
#include <vector>

#include "core/tensor.h"

namespace dd {

using Grads = std::vector<Tensor>;  // one per input; undefined where no gradient is needed
using Needs = std::vector<bool>;    // which inputs need a gradient
using BackwardFn = std::function<Grads(const Tensor& grad_out, const Needs& needs)>;

struct Edge {
  std::shared_ptr<Node> node;        // the input's producer, or
  std::shared_ptr<TensorImpl> leaf;  // the input itself when it is a leaf requiring grad
  bool needed() const { return node != nullptr || leaf != nullptr; }
};

// The version of one storage when an op used it (`input` -1 is the op's output).
struct UsedVersion {
  std::weak_ptr<Storage> storage;  // weak: a storage nobody saved may go away
  uint64_t version = 0;
  int input = -1;
};

struct Node {
  const char* name = "";  // the op, for profiles and error messages
  std::vector<Edge> inputs;
  std::vector<UsedVersion> used;  // checked before backward runs
  Shape out_shape;                // the shape the incoming gradient must have
  BackwardFn backward;
  void release() { backward = nullptr; }  // frees the saved tensors
};

// Grad mode: on by default, per thread. Off inside backward closures and under NoGradGuard.
bool grad_enabled();
class NoGradGuard {
 public:
  NoGradGuard();
  ~NoGradGuard();
  NoGradGuard(const NoGradGuard&) = delete;
  NoGradGuard& operator=(const NoGradGuard&) = delete;

 private:
  bool previous_;
};

// True when grad mode is on and any input requires grad: the op should record a node.
bool any_requires_grad(const std::vector<Tensor>& inputs);

// Attaches a node to `out` if any input requires grad (and grad mode is on); otherwise does
// nothing, and `backward` (with what it captured) is dropped at once.
void record(const char* name, Tensor& out, const std::vector<Tensor>& inputs, BackwardFn backward);

// The engine: see Tensor::backward.
void run_backward(const Tensor& root, const Tensor& gradient, bool retain_graph);

// Number of Nodes alive now (tests check that a freed graph is really freed).
int64_t live_node_count();

}  // namespace dd

// The backward engine: topological order, gradient accumulation, release of saved tensors.
#include "core/autograd.h"

#include <atomic>
#include <string>
#include <unordered_map>
#include <unordered_set>

#include "core/ops.h"
#include "core/profile.h"

namespace dd {
namespace {

thread_local bool t_grad_enabled = true;
std::atomic<int64_t> g_live_nodes{0};

// Counts live nodes so that tests can see a graph being freed.
struct CountedNode : Node {
  CountedNode() { g_live_nodes++; }
  ~CountedNode() { g_live_nodes--; }
};

// a + b for gradients (contiguous result; shapes already equal).
Tensor accumulate(const Tensor& have, const Tensor& incoming) {
  if (!have.defined()) return incoming;
  return add(have, incoming);
}

}  // namespace

bool grad_enabled() {
  return t_grad_enabled;
}
NoGradGuard::NoGradGuard() : previous_(t_grad_enabled) {
  t_grad_enabled = false;
}
NoGradGuard::~NoGradGuard() {
  t_grad_enabled = previous_;
}
int64_t live_node_count() {
  return g_live_nodes.load();
}

bool any_requires_grad(const std::vector<Tensor>& inputs) {
  if (!t_grad_enabled) return false;
  for (const Tensor& t : inputs) {
    if (t.defined() && t.requires_grad()) return true;
  }
  return false;
}

void record(const char* name, Tensor& out, const std::vector<Tensor>& inputs, BackwardFn backward) {
  if (!any_requires_grad(inputs)) return;
  auto node = std::make_shared<CountedNode>();
  node->name = name;
  node->out_shape = out.shape();
  node->backward = std::move(backward);
  node->inputs.reserve(inputs.size());
  node->used.reserve(inputs.size() + 1);
  for (size_t i = 0; i < inputs.size(); ++i) {
    const Tensor& t = inputs[i];
    if (t.defined()) {
      node->used.push_back({t.impl().storage, t.impl().storage->version(), static_cast<int>(i)});
    }
    Edge e;
    if (t.defined() && t.requires_grad()) {
      if (t.grad_fn()) {
        e.node = t.grad_fn();
      } else {
        e.leaf = t.impl_ptr();
      }
    }
    node->inputs.push_back(std::move(e));
  }
  node->used.push_back({out.impl().storage, out.impl().storage->version(), -1});
  out.impl().grad_fn = node;
  out.impl().requires_grad = true;
}

namespace {

// True if g is the only reference to its impl and its storage, which it covers exactly: nothing
// else can see its values, so a leaf may keep it as its gradient instead of a copy.
bool sole_owner(const Tensor& g) {
  const std::shared_ptr<TensorImpl>& impl = g.impl_ptr();
  return impl.use_count() == 1 && impl->storage.use_count() == 1 && !impl->grad_fn && !impl->grad &&
         g.is_contiguous() && impl->offset == 0 && impl->storage->numel() == g.numel();
}

// g is taken by value so that the caller can move its last reference in: a weight's gradient,
// made by the op's backward for this leaf alone, is then kept as it is rather than copied (the
// copies of all the weights' gradients were 15 ms of the demo's step, docs/BENCHMARKS.md
// section 8).
void accumulate_into_leaf(TensorImpl& leaf, Tensor g) {
  DD_CHECK(g.shape() == leaf.shape, "backward: gradient of shape ", shape_str(g.shape()),
           " for a leaf of shape ", shape_str(leaf.shape));
  if (!leaf.grad) {
    if (sole_owner(g)) {
      leaf.grad = g.impl_ptr();
    } else {
      leaf.grad = g.contiguous().clone().impl_ptr();  // own copy: never alias another tensor
    }
  } else {
    Tensor(leaf.grad).add_(g);
  }
}

// Refuses to run the closure of `node` when a tensor it used was written in place since.
void check_versions(const Node& node) {
  for (const UsedVersion& u : node.used) {
    const std::shared_ptr<Storage> storage = u.storage.lock();
    if (!storage || storage->version() == u.version) continue;
    const std::string which =
        u.input < 0 ? std::string("the output") : "input " + std::to_string(u.input);
    throw_error(
        "backward: ", which, " of '", node.name,
        "' was written in place (fill_, copy_, add_ or mul_) after the op used it (version ",
        u.version, ", now ", storage->version(),
        "); its gradient would come from the new values. Write into a clone() instead");
  }
}

// Nodes reachable from root, in an order where every node comes before its inputs' nodes.
std::vector<Node*> topological_order(Node* root) {
  std::vector<Node*> order;
  std::unordered_set<Node*> visited;
  // Iterative post-order DFS (graphs of deep networks would overflow a recursive one).
  std::vector<std::pair<Node*, size_t>> stack{{root, 0}};
  visited.insert(root);
  while (!stack.empty()) {
    auto& [node, next] = stack.back();
    if (next < node->inputs.size()) {
      Node* child = node->inputs[next++].node.get();
      if (child != nullptr && visited.insert(child).second) stack.push_back({child, 0});
    } else {
      order.push_back(node);
      stack.pop_back();
    }
  }
  return std::vector<Node*>(order.rbegin(), order.rend());
}

}  // namespace

void run_backward(const Tensor& root, const Tensor& gradient, bool retain_graph) {
  DD_CHECK(root.requires_grad(), "backward: tensor does not require grad and has no grad_fn");
  Tensor seed = gradient;
  if (!seed.defined()) {
    DD_CHECK(root.numel() == 1, "backward: a gradient is needed for a non-scalar root of shape ",
             root.shape_str());
    seed = Tensor::ones(root.shape());
  }
  DD_CHECK(seed.shape() == root.shape(), "backward: gradient of shape ", seed.shape_str(),
           " for a root of shape ", root.shape_str());

  NoGradGuard no_grad;  // backward closures record nothing
  const profile::BackwardPass backward_pass;
  if (root.is_leaf()) {
    accumulate_into_leaf(root.impl(), seed);
    return;
  }
  std::shared_ptr<Node> keep_root = root.grad_fn();  // the graph stays alive during the walk
  const std::vector<Node*> order = topological_order(keep_root.get());
  std::unordered_map<Node*, Tensor> grads;
  grads[keep_root.get()] = seed;

  for (Node* node : order) {
    auto it = grads.find(node);
    if (it == grads.end()) continue;  // no gradient reached this node
    Tensor g = std::move(it->second);
    grads.erase(it);  // frees the gradient as soon as it has been used
    DD_CHECK(node->backward != nullptr, "backward: the graph through '", node->name,
             "' was already freed; pass retain_graph=true to backward twice");
    DD_CHECK(g.shape() == node->out_shape, "backward: '", node->name, "' got a gradient of shape ",
             g.shape_str(), " for an output of shape ", shape_str(node->out_shape));
    check_versions(*node);
    Needs needs(node->inputs.size());
    for (size_t i = 0; i < needs.size(); ++i) needs[i] = node->inputs[i].needed();
    Grads input_grads;
    {
      const profile::Scope profile_scope(node->name);
      input_grads = node->backward(g, needs);
    }
    DD_CHECK(input_grads.size() == node->inputs.size(), "backward: '", node->name, "' returned ",
             input_grads.size(), " gradients for ", node->inputs.size(), " inputs");
    if (!retain_graph) node->release();
    for (size_t i = 0; i < input_grads.size(); ++i) {
      const Edge& e = node->inputs[i];
      if (!e.needed() || !input_grads[i].defined()) continue;
      if (e.node) {
        Tensor& slot = grads[e.node.get()];
        slot = accumulate(slot, input_grads[i]);
      } else {
        accumulate_into_leaf(*e.leaf, std::move(input_grads[i]));
      }
    }
  }
}

}  // namespace dd

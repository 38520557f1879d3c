// Small views of a training batch shared by the model's forward and the step's losses.
#pragma once

#include "core/ops.h"
#include "core/tensor.h"

namespace dd::dynamicdepth {

// Frame f of [B, F, C, H, W] -> [B, C, H, W].
inline Tensor frame(const Tensor& frames, int f) {
  return frames.select(1, f).contiguous();
}

// Per-sample 0/1 flags [B] -> [B, 1, 1, 1] for broadcasting into maps.
inline Tensor per_sample(const Tensor& flags) {
  return flags.reshape({flags.size(0), 1, 1, 1});
}

// 1 - x, elementwise: the complement of a 0/1 mask or of per-sample flags.
inline Tensor one_minus(const Tensor& x) {
  return sub(Tensor::ones(x.shape()), x);
}

}  // namespace dd::dynamicdepth

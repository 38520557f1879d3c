// Raw kernels of Monodepth2's SSIM loss map, fused: no padded copies, no chain of pooling ops.
//
// Per pixel and channel, over a 3x3 window of a reflection padding of 1 (ReflectionPad2d(1)):
//   mu_x = mean(x), mu_y = mean(y), sigma_x = mean(x^2) - mu_x^2, sigma_y likewise,
//   sigma_xy = mean(x*y) - mu_x*mu_y, C1 = 0.01^2, C2 = 0.03^2,
//   SSIM = (2 mu_x mu_y + C1)(2 sigma_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(sigma_x + sigma_y + C2)),
//   out = clamp((1 - SSIM) / 2, 0, 1).
// The windows read the reflected indices directly (row -1 is row 1, row H is row H-2, and the
// same for columns). The 3x3 sums are separable: a vertical sum of three rows into a row buffer,
// then a horizontal 3-tap sum.
//
// The backward is the transpose of that: per pixel, the loss gives four maps (d/dmu_x, d/dmu_y,
// d/dmean(x^2) = d/dmean(y^2), d/dmean(xy)); each input pixel then gathers the maps of the
// windows that contain it, which through the reflection is a 3-tap sum with zero padding plus the
// reflected rows/columns folded back (the neighbour of index 1 at index 0 and of index n-2 at
// n-1 count twice). Gathering, not scattering, keeps the threads' writes disjoint.
#pragma once

#include <cstdint>

namespace dd {
namespace kernels {

// x, y [P, H, W] (P = N*C planes, contiguous) -> out [P, H, W]. Requires H >= 2 and W >= 2.
void ssim_loss_forward(const float* x, const float* y, float* out, int64_t P, int64_t H, int64_t W);

// x, y, gout [P, H, W] -> dx, dy [P, H, W] (overwritten; either may be null). The gradient of
// the clamp is taken as 1 on [0, 1], bounds included, and 0 outside (PyTorch's clamp, like
// dd::clamp).
void ssim_loss_backward(const float* x, const float* y, const float* gout, float* dx, float* dy,
                        int64_t P, int64_t H, int64_t W);

}  // namespace kernels
}  // namespace dd

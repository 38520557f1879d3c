// Raw kernels of resampling, on contiguous NCHW floats: bilinear grid sampling (the image and
// feature warps of Monodepth2 / ManyDepth / DynamicDepth) and nearest / bilinear upsampling (the
// decoder's x2 upsampling and the disparity upsampling to full resolution).
//
// Semantics are PyTorch's (F.grid_sample mode="bilinear", F.interpolate mode="nearest" with an
// integer scale and mode="bilinear" to a size), so trained weights and losses carry over.
//
// Every kernel uses both cores at batch 1 as well as batch 4, and no backward races:
//  - grid_sample splits output pixels into tiles of 64: the 2x2 block and weights of each pixel
//    are computed once per tile (16 pixels at a time with AVX-512, 8 with AVX2 + FMA:
//    grid_sample_avx2.cpp) and reused for every channel,
//    whose loop is then two 8-byte loads and 4 multiply-adds per output. Its input gradient is a
//    scatter-add, made race-free by splitting whole images between threads when the batch
//    allows it, otherwise by splitting channels (each thread owns its dx planes; the small grid
//    gradient is summed over threads), or for few channels by private dx buffers summed after
//    (see grid_sample_backward).
//  - the upsampling backwards are written as gathers over input rows (each input row collects the
//    output rows that read it), so threads write disjoint rows of dx.
// Out-of-range taps of grid_sample are read from the nearest in-image 2x2 block with a weight of
// 0: x must be finite (an inf or NaN near the border would leak into samples outside it).
#pragma once

#include <cstdint>

namespace dd {
namespace kernels {

// ---- grid_sample, bilinear ----
// x [N, C, H, W], grid [N, Ho, Wo, 2] of (x, y) normalised to [-1, 1] -> y [N, C, Ho, Wo].
// Unnormalised source position: align_corners ix = (gx + 1) / 2 * (W - 1), else
// ix = ((gx + 1) * W - 1) / 2 (likewise iy with H). border=false (zeros): taps outside the image
// contribute 0; border=true: the position is clipped to [0, W - 1] x [0, H - 1] first.
void grid_sample_forward(const float* x, const float* grid, float* y, int64_t N, int64_t C,
                         int64_t H, int64_t W, int64_t Ho, int64_t Wo, bool border,
                         bool align_corners);

// dy [N, C, Ho, Wo], x [N, C, H, W], grid [N, Ho, Wo, 2] -> dx [N, C, H, W], dgrid [N, Ho, Wo, 2].
// dx is ACCUMULATED into (+=): a scatter needs a zeroed buffer anyway, and a cost volume that warps
// one feature map many times sums the gradients of all its warps in one buffer for free.
// dgrid is overwritten. Either may be null when not needed (null dgrid skips the reads of x, null
// dx the scatter). Where the border clip is active the grid gradient of the clipped coordinate
// is 0, as PyTorch's clip_coordinates_set_grad (the border itself counts as clipped).
void grid_sample_backward(const float* dy, const float* x, const float* grid, float* dx,
                          float* dgrid, int64_t N, int64_t C, int64_t H, int64_t W, int64_t Ho,
                          int64_t Wo, bool border, bool align_corners);

// ---- upsample_nearest2d, integer scale s >= 1 ----
// x [N, C, H, W] -> y [N, C, H*s, W*s], y[n, c, i, j] = x[n, c, i / s, j / s].
void upsample_nearest2d_forward(const float* x, float* y, int64_t N, int64_t C, int64_t H,
                                int64_t W, int64_t s);
// dy [N, C, H*s, W*s] -> dx [N, C, H, W] (overwritten): the sum of each s x s block.
void upsample_nearest2d_backward(const float* dy, float* dx, int64_t N, int64_t C, int64_t H,
                                 int64_t W, int64_t s);

// ---- upsample_bilinear2d to a size ----
// x [N, C, H, W] -> y [N, C, Ho, Wo]. Source row of output row i (columns alike):
// align_corners: src = i * (H - 1) / (Ho - 1) (0 when Ho = 1);
// else src = max((i + 0.5) * H / Ho - 0.5, 0). Taps floor(src) and floor(src) + 1 (the last row
// repeats at the bottom edge), weights 1 - frac and frac (the position in double, as PyTorch 1.13
// computes it).
void upsample_bilinear2d_forward(const float* x, float* y, int64_t N, int64_t C, int64_t H,
                                 int64_t W, int64_t Ho, int64_t Wo, bool align_corners);
// dy [N, C, Ho, Wo] -> dx [N, C, H, W] (overwritten).
void upsample_bilinear2d_backward(const float* dy, float* dx, int64_t N, int64_t C, int64_t H,
                                  int64_t W, int64_t Ho, int64_t Wo, bool align_corners);

namespace testing {
// Tests only: true makes grid_sample take its portable scalar loops (the path of builds without
// AVX2 + FMA and of images 1 pixel high or wide) so that they are tested on this machine too.
void set_sample_scalar_only(bool on);
}  // namespace testing

}  // namespace kernels
}  // namespace dd

// Depth evaluation (METHOD.md section 8; the paper's Tables 1 and 2): the seven metrics of the
// supplementary, computed per image as Monodepth2's evaluate_depth.py does and averaged over
// images, plus the same metrics restricted to the dynamic-object pixels S_t (Table 2).
//
// Per image (align_prediction, then compute_errors):
//   1. The predicted depth [1, h, w] is inverted to disparity, resized bilinearly to the ground
//      truth's size (cv::resize INTER_LINEAR, half-pixel centres: what Monodepth2 does with
//      cv2.resize on its disparity) and inverted back. Resizing the disparity rather than the
//      depth matters at object edges, where the two interpolations differ.
//   2. Valid pixels: GT in (min_depth, max_depth] (Monodepth2: strict < max; the two differ only
//      on pixels at exactly max_depth) and inside the crop box (Garg for KITTI, the
//      416x128-equivalent region for Cityscapes).
//   3. Median scaling: prediction x median(gt) / median(pred) over the valid pixels (numpy's
//      median: the mean of the two middle values for an even count); the ratio is reported.
//   4. The scaled prediction is clamped to [min_depth, max_depth]; metrics over the valid pixels.
// Dynamic metrics: the same valid pixels intersected with S_t (nearest-resized to the GT size),
// reusing the image's ratio from step 3; averaged only over images that have such pixels.
// Metrics are accumulated in double.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "dynamicdepth/data/kitti.h"  // data::CropBox, data::garg_crop

namespace dd::data {
struct Batch;
}

namespace dd::dynamicdepth {

// Monodepth2's compute_errors, one image's worth.
struct DepthMetrics {
  double abs_rel = 0;   // mean |gt - pred| / gt
  double sq_rel = 0;    // mean (gt - pred)^2 / gt
  double rmse = 0;      // sqrt(mean (gt - pred)^2)
  double rmse_log = 0;  // sqrt(mean (log gt - log pred)^2)
  double a1 = 0;        // fraction with max(gt / pred, pred / gt) < 1.25
  double a2 = 0;        //   ... < 1.25^2
  double a3 = 0;        //   ... < 1.25^3

  static constexpr int kCount = 7;
  std::array<double, kCount> values() const {
    return {abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3};
  }
  // "abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3" (the JSON keys of report.h)
  static const std::array<const char*, kCount>& keys();
  DepthMetrics& operator+=(const DepthMetrics& o);
  DepthMetrics& operator/=(double n);
};

// The metrics of n (gt, pred) pairs (gt, pred > 0). n = 0 gives all zeros.
DepthMetrics compute_errors(const float* gt, const float* pred, int64_t n);
DepthMetrics compute_errors(const std::vector<float>& gt, const std::vector<float>& pred);

// numpy's median (the mean of the two middle values for an even count); v is reordered.
double median_of(std::vector<float>& v);
double median_of(std::vector<double>& v);

enum class EvalCrop {
  None,        // every pixel
  Garg,        // KITTI Eigen split: data::garg_crop of each GT's own size
  Cityscapes,  // data::cityscapes_eval_crop: the 416x128-equivalent region of the 512x192 frame
  Box,         // EvalOptions::box, in GT pixels
};

struct EvalOptions {
  double min_depth = 1e-3, max_depth = 80.0;
  EvalCrop crop = EvalCrop::None;
  data::CropBox box;           // used when crop == Box
  bool median_scaling = true;  // off: ratio 1 (the prediction is taken as metric)
  double pred_scale = 1.0;     // Monodepth2's pred_depth_scale_factor, applied before the ratio

  static EvalOptions kitti_eigen();  // Garg crop, (1e-3, 80]
  static EvalOptions cityscapes();   // the Cityscapes region, (1e-3, 80]
};

// The crop box for a GT of height x width under `options` (the whole image for EvalCrop::None).
// Throws when a Box does not fit the image.
data::CropBox eval_crop_box(const EvalOptions& options, int64_t height, int64_t width);

// The prediction brought to the ground truth (steps 1-4 above).
struct AlignedPrediction {
  Tensor depth;  // [1, Hgt, Wgt] scaled and clamped prediction (everywhere, not only valid pixels)
  Tensor valid;  // [1, Hgt, Wgt] 0/1: GT in range and inside the crop
  double ratio = 1;
  int64_t n_valid = 0;
};
// pred_depth [1, h, w] (or [h, w], [1, 1, h, w]) > 0, gt_depth [1, Hgt, Wgt] in metres (0 = none).
AlignedPrediction align_prediction(const Tensor& pred_depth, const Tensor& gt_depth,
                                   const EvalOptions& options);

// A 0/1 mask (S_t) [1, h, w] (or [h, w], [1, 1, h, w]) brought to [1, height, width] by
// cv::INTER_NEAREST_EXACT, so that pixel centres line up as in the bilinear resize of the
// prediction; at that size already, the mask itself.
Tensor mask_at_size(const Tensor& mask, int64_t height, int64_t width);

// Calls f(b, prediction [1, h, w], GT [1, H, W], S_t [1, H, W] or undefined) for every sample b
// of a batch with depth; S_t = batch.masks[b, target] where the sample has masks. pred_depth
// [B, 1, h, w]; `what` names the caller in the shape error.
void for_each_sample_with_depth(
    const data::Batch& batch, const Tensor& pred_depth, const char* what,
    const std::function<void(int64_t, const Tensor&, const Tensor&, const Tensor&)>& f);

// One image's evaluation.
struct ImageEval {
  DepthMetrics all;
  DepthMetrics dynamic;   // zeros when n_dynamic == 0
  double ratio = 1;       // median(gt) / median(pred) (1 without median scaling)
  int64_t n_valid = 0;    // GT pixels evaluated (0: no valid GT, the image does not count)
  int64_t n_dynamic = 0;  // of them inside S_t
};
// dynamic_mask: S_t as 0/1 [1, H, W] (or [H, W], [1, 1, H, W]) at any size, nearest-resized to the
// GT (cv::INTER_NEAREST_EXACT: pixel centres line up as in the bilinear resize of the prediction);
// undefined: no dynamic metrics for this image.
ImageEval evaluate_image(const Tensor& pred_depth, const Tensor& gt_depth,
                         const Tensor& dynamic_mask, const EvalOptions& options);

// The median-scaled constant-depth baseline: a constant prediction everywhere. With median scaling
// every constant gives the same result (the prediction becomes median(gt)), so this is the floor
// any depth network must beat.
ImageEval evaluate_constant_baseline(const Tensor& gt_depth, const Tensor& dynamic_mask,
                                     const EvalOptions& options);

// Averages over images.
struct EvalResult {
  DepthMetrics all;                      // mean over images with valid GT
  DepthMetrics dynamic;                  // mean over images with dynamic GT pixels
  int64_t images = 0;                    // images in `all`
  int64_t images_dynamic = 0;            // images in `dynamic`
  int64_t images_without_gt = 0;         // added but skipped: no valid GT pixel
  double ratio_mean = 0, ratio_std = 0;  // population std (numpy's np.std), over `images`
  double ratio_median = 0;
  double ratio_std_rel = 0;  // std(ratios / median): Monodepth2's printed "std"
};

class Evaluator {
 public:
  explicit Evaluator(EvalOptions options = {}) : options_(options) {}

  // Evaluates and accumulates one image; returns its evaluation.
  ImageEval add(const Tensor& pred_depth, const Tensor& gt_depth, const Tensor& dynamic_mask = {});
  // Accumulates an evaluation made elsewhere (e.g. evaluate_constant_baseline).
  void add(const ImageEval& e);
  // Every sample of a batch with has_depth; S_t = batch.masks[b, target] where has_masks.
  // pred_depth [B, 1, h, w].
  void add_batch(const data::Batch& batch, const Tensor& pred_depth);

  EvalResult result() const;
  const std::vector<ImageEval>& images() const { return images_; }
  const EvalOptions& options() const { return options_; }

 private:
  EvalOptions options_;
  std::vector<ImageEval> images_;
};

}  // namespace dd::dynamicdepth

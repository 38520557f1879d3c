#include "dynamicdepth/metrics.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "core/autograd.h"
#include "core/error.h"
#include "dynamicdepth/data/cityscapes.h"
#include "dynamicdepth/data/sample.h"

namespace dd::dynamicdepth {

namespace {

// A single-channel map as [1, H, W], [1, 1, H, W] or [H, W]: its contiguous data (kept alive by
// `t`) and its H, W. Outside autograd: evaluation never differentiates.
struct Plane {
  Tensor t;
  int64_t h = 0, w = 0;
  const float* data() const { return t.data(); }
};

Plane plane_of(const Tensor& x, const char* what) {
  DD_CHECK(x.defined(), "evaluate: ", what, " is undefined");
  const auto& s = x.shape();
  const bool ok =
      (s.size() == 2) || (s.size() == 3 && s[0] == 1) || (s.size() == 4 && s[0] == 1 && s[1] == 1);
  DD_CHECK(ok, "evaluate: ", what, " must be [1, H, W] (or [H, W], [1, 1, H, W]), got ",
           x.shape_str());
  NoGradGuard no_grad;
  Plane p;
  p.t = x.detach().contiguous();
  p.h = s[s.size() - 2];
  p.w = s[s.size() - 1];
  DD_CHECK(p.h > 0 && p.w > 0, "evaluate: ", what, " is empty, got ", x.shape_str());
  return p;
}

}  // namespace

const std::array<const char*, DepthMetrics::kCount>& DepthMetrics::keys() {
  static const std::array<const char*, kCount> k = {"abs_rel", "sq_rel", "rmse", "rmse_log",
                                                    "a1",      "a2",     "a3"};
  return k;
}

DepthMetrics& DepthMetrics::operator+=(const DepthMetrics& o) {
  abs_rel += o.abs_rel;
  sq_rel += o.sq_rel;
  rmse += o.rmse;
  rmse_log += o.rmse_log;
  a1 += o.a1;
  a2 += o.a2;
  a3 += o.a3;
  return *this;
}

DepthMetrics& DepthMetrics::operator/=(double n) {
  abs_rel /= n;
  sq_rel /= n;
  rmse /= n;
  rmse_log /= n;
  a1 /= n;
  a2 /= n;
  a3 /= n;
  return *this;
}

DepthMetrics compute_errors(const float* gt, const float* pred, int64_t n) {
  DepthMetrics m;
  if (n <= 0) return m;
  double abs_rel = 0, sq_rel = 0, sq = 0, sq_log = 0;
  int64_t a1 = 0, a2 = 0, a3 = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double g = gt[i], p = pred[i];
    const double thresh = std::max(g / p, p / g);
    a1 += thresh < 1.25;
    a2 += thresh < 1.25 * 1.25;
    a3 += thresh < 1.25 * 1.25 * 1.25;
    const double d = g - p, dl = std::log(g) - std::log(p);
    sq += d * d;
    sq_log += dl * dl;
    abs_rel += std::abs(d) / g;
    sq_rel += d * d / g;
  }
  const double dn = double(n);
  m.abs_rel = abs_rel / dn;
  m.sq_rel = sq_rel / dn;
  m.rmse = std::sqrt(sq / dn);
  m.rmse_log = std::sqrt(sq_log / dn);
  m.a1 = double(a1) / dn;
  m.a2 = double(a2) / dn;
  m.a3 = double(a3) / dn;
  return m;
}

DepthMetrics compute_errors(const std::vector<float>& gt, const std::vector<float>& pred) {
  DD_CHECK(gt.size() == pred.size(), "compute_errors: gt and pred must have the same length, got ",
           gt.size(), " and ", pred.size());
  return compute_errors(gt.data(), pred.data(), int64_t(gt.size()));
}

namespace {
template <typename T>
double median_impl(std::vector<T>& v) {
  DD_CHECK(!v.empty(), "median_of: empty input");
  const size_t n = v.size(), mid = n / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  const double hi = v[mid];
  if (n % 2 == 1) return hi;
  // The lower middle is the largest of the part before mid.
  const double lo = *std::max_element(v.begin(), v.begin() + mid);
  return 0.5 * (lo + hi);
}
}  // namespace

double median_of(std::vector<float>& v) {
  return median_impl(v);
}

double median_of(std::vector<double>& v) {
  return median_impl(v);
}

EvalOptions EvalOptions::kitti_eigen() {
  EvalOptions o;
  o.crop = EvalCrop::Garg;
  return o;
}

EvalOptions EvalOptions::cityscapes() {
  EvalOptions o;
  o.crop = EvalCrop::Cityscapes;
  return o;
}

data::CropBox eval_crop_box(const EvalOptions& o, int64_t height, int64_t width) {
  switch (o.crop) {
    case EvalCrop::None:
      return data::CropBox{0, height, 0, width};
    case EvalCrop::Garg:
      return data::garg_crop(height, width);
    case EvalCrop::Cityscapes:
      return data::cityscapes_eval_crop(height, width);
    case EvalCrop::Box: {
      const data::CropBox& b = o.box;
      DD_CHECK(0 <= b.top && b.top < b.bottom && b.bottom <= height && 0 <= b.left &&
                   b.left < b.right && b.right <= width,
               "evaluate: crop box rows [", b.top, ", ", b.bottom, ") columns [", b.left, ", ",
               b.right, ") does not fit a ", height, " x ", width, " ground truth");
      return b;
    }
  }
  throw_error("evaluate: unknown crop kind");
}

Tensor mask_at_size(const Tensor& mask, int64_t height, int64_t width) {
  const Plane m = plane_of(mask, "dynamic mask");
  if (m.h == height && m.w == width) return m.t.reshape({1, height, width});
  cv::Mat src(int(m.h), int(m.w), CV_32F, const_cast<float*>(m.data()));
  cv::Mat s;
  cv::resize(src, s, cv::Size(int(width), int(height)), 0, 0, cv::INTER_NEAREST_EXACT);
  Tensor out = Tensor::empty({1, height, width});
  for (int64_t y = 0; y < height; ++y)
    std::copy_n(s.ptr<float>(int(y)), width, out.data() + y * width);
  return out;
}

AlignedPrediction align_prediction(const Tensor& pred_depth, const Tensor& gt_depth,
                                   const EvalOptions& o) {
  DD_CHECK(o.min_depth > 0 && o.max_depth > o.min_depth,
           "evaluate: need 0 < min_depth < max_depth, got ", o.min_depth, " and ", o.max_depth);
  DD_CHECK(o.pred_scale > 0, "evaluate: pred_scale must be > 0, got ", o.pred_scale);
  const Plane pred = plane_of(pred_depth, "prediction");
  const Plane gt = plane_of(gt_depth, "ground truth");
  const int64_t H = gt.h, W = gt.w;

  // 1. depth -> disparity -> bilinear resize to the GT -> depth. At the GT's size already, the
  // depth is used as it is (no float round trip through 1 / d).
  for (int64_t i = 0; i < pred.h * pred.w; ++i) {
    const float d = pred.data()[i];
    DD_CHECK(std::isfinite(d) && d > 0,
             "evaluate: predicted depth must be positive and finite, got ", d, " at row ",
             i / pred.w, " column ", i % pred.w);
  }
  const bool resize = pred.h != H || pred.w != W;
  cv::Mat disp_gt;
  if (resize) {
    cv::Mat disp(int(pred.h), int(pred.w), CV_32F);
    float* disp_data = disp.ptr<float>();
    for (int64_t i = 0; i < pred.h * pred.w; ++i) disp_data[i] = 1.f / pred.data()[i];
    cv::resize(disp, disp_gt, cv::Size(int(W), int(H)), 0, 0, cv::INTER_LINEAR);
  }

  AlignedPrediction out;
  out.depth = Tensor::empty({1, H, W});
  out.valid = Tensor::zeros({1, H, W});
  float* depth = out.depth.data();
  float* valid = out.valid.data();
  const data::CropBox box = eval_crop_box(o, H, W);
  std::vector<float> gt_valid, pred_valid;
  const float min_f = float(o.min_depth), max_f = float(o.max_depth);
  for (int64_t y = 0; y < H; ++y) {
    const float* drow = resize ? disp_gt.ptr<float>(int(y)) : nullptr;
    for (int64_t x = 0; x < W; ++x) {
      const int64_t i = y * W + x;
      const double d = resize ? 1.0 / double(drow[x]) : double(pred.data()[i]);
      depth[i] = float(o.pred_scale * d);
      const float g = gt.data()[i];
      // 2. GT in (min, max] and inside the crop. Compared in float32 as numpy compares Monodepth2's
      // float32 GT with MIN_DEPTH, so a stored 1e-3f is out.
      if (g > min_f && g <= max_f && y >= box.top && y < box.bottom && x >= box.left &&
          x < box.right) {
        valid[i] = 1.f;
        gt_valid.push_back(g);
        pred_valid.push_back(depth[i]);
      }
    }
  }
  out.n_valid = int64_t(gt_valid.size());
  // 3. Median scaling over the valid pixels.
  if (o.median_scaling && out.n_valid > 0) out.ratio = median_of(gt_valid) / median_of(pred_valid);
  // 4. Scale and clamp, everywhere (the valid pixels are what the metrics read).
  for (int64_t i = 0; i < H * W; ++i)
    depth[i] = std::clamp(float(double(depth[i]) * out.ratio), min_f, max_f);
  return out;
}

ImageEval evaluate_image(const Tensor& pred_depth, const Tensor& gt_depth,
                         const Tensor& dynamic_mask, const EvalOptions& o) {
  const AlignedPrediction a = align_prediction(pred_depth, gt_depth, o);
  const Plane gt = plane_of(gt_depth, "ground truth");
  const int64_t n = gt.h * gt.w;
  const float* pred = a.depth.data();
  const float* valid = a.valid.data();

  ImageEval e;
  e.ratio = a.ratio;
  e.n_valid = a.n_valid;
  if (a.n_valid == 0) return e;

  std::vector<float> g, p;
  g.reserve(size_t(a.n_valid));
  p.reserve(size_t(a.n_valid));
  for (int64_t i = 0; i < n; ++i)
    if (valid[i] > 0) {
      g.push_back(gt.data()[i]);
      p.push_back(pred[i]);
    }
  e.all = compute_errors(g, p);

  if (dynamic_mask.defined()) {
    const Tensor s = mask_at_size(dynamic_mask, gt.h, gt.w);
    const float* sd = s.data();
    g.clear();
    p.clear();
    for (int64_t i = 0; i < n; ++i) {
      if (valid[i] > 0 && sd[i] > 0.5f) {
        g.push_back(gt.data()[i]);
        p.push_back(pred[i]);
      }
    }
    e.n_dynamic = int64_t(g.size());
    e.dynamic = compute_errors(g, p);
  }
  return e;
}

ImageEval evaluate_constant_baseline(const Tensor& gt_depth, const Tensor& dynamic_mask,
                                     const EvalOptions& o) {
  const Plane gt = plane_of(gt_depth, "ground truth");
  return evaluate_image(Tensor::ones({1, gt.h, gt.w}), gt_depth, dynamic_mask, o);
}

ImageEval Evaluator::add(const Tensor& pred_depth, const Tensor& gt_depth,
                         const Tensor& dynamic_mask) {
  const ImageEval e = evaluate_image(pred_depth, gt_depth, dynamic_mask, options_);
  images_.push_back(e);
  return e;
}

void Evaluator::add(const ImageEval& e) {
  images_.push_back(e);
}

void for_each_sample_with_depth(
    const data::Batch& batch, const Tensor& pred_depth, const char* what,
    const std::function<void(int64_t, const Tensor&, const Tensor&, const Tensor&)>& f) {
  DD_CHECK(pred_depth.dim() == 4 && pred_depth.size(0) == batch.size && pred_depth.size(1) == 1,
           what, ": batch prediction must be [B, 1, h, w] with B = ", batch.size, ", got ",
           pred_depth.shape_str());
  for (int64_t b = 0; b < batch.size; ++b) {
    if (batch.has_depth.at({b}) < 0.5f) continue;
    Tensor mask;
    if (batch.has_masks.defined() && batch.has_masks.at({b}) > 0.5f)
      mask = batch.masks.select(0, b).select(0, batch.target);  // [1, H, W]
    f(b, pred_depth.select(0, b), batch.depth_gt.at(size_t(b)), mask);
  }
}

void Evaluator::add_batch(const data::Batch& batch, const Tensor& pred_depth) {
  for_each_sample_with_depth(batch, pred_depth, "evaluate",
                             [this](int64_t, const Tensor& pred, const Tensor& gt,
                                    const Tensor& mask) { add(pred, gt, mask); });
}

EvalResult Evaluator::result() const {
  EvalResult r;
  std::vector<double> ratios;
  for (const ImageEval& e : images_) {
    if (e.n_valid == 0) {
      ++r.images_without_gt;
      continue;
    }
    r.all += e.all;
    ++r.images;
    ratios.push_back(e.ratio);
    if (e.n_dynamic > 0) {
      r.dynamic += e.dynamic;
      ++r.images_dynamic;
    }
  }
  if (r.images > 0) r.all /= double(r.images);
  if (r.images_dynamic > 0) r.dynamic /= double(r.images_dynamic);
  if (!ratios.empty()) {
    double sum = 0, sq = 0;
    for (double x : ratios) sum += x;
    r.ratio_mean = sum / double(ratios.size());
    for (double x : ratios) sq += (x - r.ratio_mean) * (x - r.ratio_mean);
    r.ratio_std = std::sqrt(sq / double(ratios.size()));
    r.ratio_median = median_impl(ratios);
    r.ratio_std_rel = r.ratio_median > 0 ? r.ratio_std / r.ratio_median : 0;
  }
  return r;
}

}  // namespace dd::dynamicdepth

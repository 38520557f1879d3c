#include "dynamicdepth/data/sample.h"

#include <cstring>

#include "core/error.h"

namespace dd::data {

Tensor mat4_tensor(const Eigen::Matrix4d& m) {
  Tensor t = Tensor::empty({4, 4});
  float* p = t.data();
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) p[4 * i + j] = float(m(i, j));
  }
  return t;
}

void fill_pyramid_K(const geometry::Intrinsics& cam, int64_t width, int64_t height,
                    std::array<Tensor, kNumScales>& K, std::array<Tensor, kNumScales>& inv_K) {
  for (int s = 0; s < kNumScales; ++s) {
    const Eigen::Matrix4d k = cam.K4(width, height, s);
    K[size_t(s)] = mat4_tensor(k);
    inv_K[size_t(s)] = mat4_tensor(geometry::inverse_K(k));
  }
}

namespace {

// Copies each sample's tensor (all the same shape) into slot b of a new [B, ...] tensor; plain
// memcpy, because the loader calls this from its worker threads and must not start OpenMP teams.
Tensor stack_plain(const std::vector<Tensor>& parts, const char* what,
                   const std::vector<Sample>& samples) {
  const Shape& shape = parts[0].shape();
  Shape out_shape = {int64_t(parts.size())};
  out_shape.insert(out_shape.end(), shape.begin(), shape.end());
  Tensor out = Tensor::empty(out_shape);
  const int64_t n = shape_numel(shape);
  for (size_t b = 0; b < parts.size(); ++b) {
    DD_CHECK(parts[b].shape() == shape, "collate: ", what, " of sample ", samples[b].sequence, " ",
             samples[b].frame, " is ", parts[b].shape_str(), ", sample ", samples[0].sequence, " ",
             samples[0].frame, " has ", dd::shape_str(shape));
    const Tensor c = parts[b].contiguous();
    std::memcpy(out.data() + int64_t(b) * n, c.data(), size_t(n) * sizeof(float));
  }
  return out;
}

Tensor flags(const std::vector<Sample>& samples, bool Sample::*field) {
  Tensor t = Tensor::empty({int64_t(samples.size())});
  for (size_t b = 0; b < samples.size(); ++b) t.data()[b] = samples[b].*field ? 1.f : 0.f;
  return t;
}

}  // namespace

Batch collate(const std::vector<Sample>& samples) {
  DD_CHECK(!samples.empty(), "collate: needs at least one sample");
  Batch batch;
  const int64_t B = int64_t(samples.size());
  batch.size = B;
  batch.offsets = samples[0].offsets;
  batch.target = samples[0].target;
  auto gather = [&](Tensor Sample::*field) {
    std::vector<Tensor> parts;
    for (const Sample& s : samples) parts.push_back(s.*field);
    return parts;
  };
  batch.frames = stack_plain(gather(&Sample::frames), "frames", samples);
  // Share the storage when no sample was jittered (frames_aug aliases frames in every sample).
  bool any_jitter = false, any_occ = false, any_moving = false;
  for (const Sample& s : samples) {
    any_jitter |= s.colour_jittered;
    any_occ |= s.has_true_occlusion;
    any_moving |= s.has_moving;
  }
  batch.frames_aug =
      any_jitter ? stack_plain(gather(&Sample::frames_aug), "frames_aug", samples) : batch.frames;
  batch.masks = stack_plain(gather(&Sample::masks), "masks", samples);
  if (any_occ) {
    std::vector<Tensor> V, O;
    for (const Sample& s : samples) {
      V.push_back(s.has_true_occlusion ? s.true_V : Tensor::zeros(s.masks.shape()));
      O.push_back(s.has_true_occlusion ? s.true_O : Tensor::zeros(s.masks.shape()));
    }
    batch.true_V = stack_plain(V, "true_V", samples);
    batch.true_O = stack_plain(O, "true_O", samples);
  }
  if (any_moving) {
    std::vector<Tensor> M;
    for (const Sample& s : samples)
      M.push_back(s.has_moving ? s.moving : Tensor::zeros(s.masks.shape()));
    batch.moving = stack_plain(M, "moving", samples);
  }
  for (int s = 0; s < kNumScales; ++s) {
    std::vector<Tensor> K, iK;
    for (const Sample& smp : samples) {
      K.push_back(smp.K[size_t(s)]);
      iK.push_back(smp.inv_K[size_t(s)]);
    }
    batch.K[size_t(s)] = stack_plain(K, "K", samples);
    batch.inv_K[size_t(s)] = stack_plain(iK, "inv_K", samples);
  }
  const int64_t F = int64_t(batch.offsets.size());
  batch.gt_poses = Tensor::zeros({B, F, 4, 4});
  for (int64_t b = 0; b < B; ++b) {
    const Sample& s = samples[size_t(b)];
    float* dst = batch.gt_poses.data() + b * F * 16;
    if (s.has_poses) {
      DD_CHECK(s.gt_poses.numel() == F * 16, "collate: gt_poses of sample ", s.sequence, " ",
               s.frame, " is ", s.gt_poses.shape_str(), ", expected [", F, ", 4, 4]");
      std::memcpy(dst, s.gt_poses.contiguous().data(), size_t(F * 16) * sizeof(float));
    } else {
      for (int64_t f = 0; f < F; ++f) {
        for (int i = 0; i < 4; ++i) dst[f * 16 + 5 * i] = 1.f;
      }
    }
  }
  for (const Sample& s : samples) {
    batch.intrinsics.push_back(s.intrinsics);
    batch.depth_gt.push_back(s.has_depth ? s.depth_gt : Tensor());
    batch.sequence.push_back(s.sequence);
    batch.frame.push_back(s.frame);
    batch.index.push_back(s.index);
  }
  batch.has_masks = flags(samples, &Sample::has_masks);
  batch.has_true_occlusion = flags(samples, &Sample::has_true_occlusion);
  batch.has_moving = flags(samples, &Sample::has_moving);
  batch.has_depth = flags(samples, &Sample::has_depth);
  batch.has_poses = flags(samples, &Sample::has_poses);
  batch.colour_jittered = flags(samples, &Sample::colour_jittered);
  batch.flipped = flags(samples, &Sample::flipped);
  batch.static_camera = flags(samples, &Sample::static_camera);
  batch.zero_pose = flags(samples, &Sample::zero_pose);
  return batch;
}

}  // namespace dd::data

// The losses of one training step, from what the networks and DOMD produced (METHOD.md section 6,
// Eq. 11): the depth prior's own automasked loss, and the multi-frame net's L_or (Eq. 9, S1), L_c
// (Eq. 5-6) into D^pr, ManyDepth's consistency term into D_t and the smoothness (Eq. 10), at four
// scales. DynamicDepthModel::training_step runs the networks and calls step_losses; the parity
// test (tests/dynamicdepth/test_step_parity.cpp) calls it on fixed network outputs and compares
// every term and gradient with a PyTorch implementation (tests/reference/gen_step_fixtures.py).
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "dynamicdepth/config.h"
#include "dynamicdepth/data/sample.h"
#include "dynamicdepth/domd.h"

namespace dd::dynamicdepth {

// What a step trains (METHOD.md section 7): everything, the depth prior and pose net alone (the
// first phase without joint training), or the multi-frame net with the others frozen.
enum class Phase { Joint, PriorOnly, MultiFrame };

struct StepResult {
  std::vector<std::pair<std::string, Tensor>> terms;  // named scalar terms, for logs and checks
  std::vector<std::pair<std::string, Tensor>> coarse_terms;  // scales 1-3: for checks only
  Tensor total;                                              // what backward() starts from
  Tensor depth_prior, depth;                                 // [B, 1, H, W] at scale 0, detached
};

// What the losses read of the networks' outputs for a batch of B frames of H x W.
struct NetworkOutputs {
  Tensor T_prev, T_next;           // T_{t->t-1}, T_{t->t+1} of the pose net [B, 4, 4]
  std::vector<Tensor> disp_prior;  // D^pr's sigmoid disparities, s = 0..3 [B, 1, H/2^s, W/2^s]
  // The multi-frame net's, and what it was matched against; unused in Phase::PriorOnly.
  std::vector<Tensor> disp_multi;   // D_t's, the same shapes
  DomdResult domd_prev, domd_next;  // I^d, V, O of t-1 and t+1 (the plain frames without DOMD)
  Tensor cv_argmin_depth, cv_confidence;  // of the cost volume [B, 1, H/4, W/4]
};

// The per-net totals (Eq. 11) and their named terms. `gen` draws the automasking tie-break noise,
// of standard deviation automask_noise (Monodepth2's 1e-5; the parity test takes 0).
StepResult step_losses(const Config& config, const data::Batch& batch, const NetworkOutputs& out,
                       Phase phase, Generator& gen, float automask_noise = 1e-5f);

}  // namespace dd::dynamicdepth

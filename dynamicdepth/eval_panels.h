// Panels of an evaluation: one picture per sample (I_{t-1}, the lookup frame I^d_{t-1}, D^pr,
// D_t and, where the sample has ground truth, D_t's error map), for `ddepth eval` and the demo.
#pragma once

#include <functional>
#include <string>

#include "dynamicdepth/evaluate.h"

namespace dd::dynamicdepth {

// An `on_batch` for evaluate_model that writes DIR/PREFIX_<i>.png for the first `count` samples
// it sees (i = 0, 1, ...), in the order evaluated.
std::function<void(const data::Batch&, const Prediction&)> panel_writer(const std::string& dir,
                                                                        const std::string& prefix,
                                                                        int count,
                                                                        const EvalOptions& eval);

}  // namespace dd::dynamicdepth

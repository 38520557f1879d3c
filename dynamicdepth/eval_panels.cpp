#include "dynamicdepth/eval_panels.h"

#include <memory>
#include <vector>

#include "dynamicdepth/visualize.h"

namespace dd::dynamicdepth {

std::function<void(const data::Batch&, const Prediction&)> panel_writer(const std::string& dir,
                                                                        const std::string& prefix,
                                                                        int count,
                                                                        const EvalOptions& eval) {
  auto written = std::make_shared<int>(0);
  return [=](const data::Batch& batch, const Prediction& p) {
    for (int64_t b = 0; b < batch.size && *written < count; ++b) {
      std::vector<Tile> tiles = {
          {"I_{t-1}", image_to_bgr(batch.frames.select(0, b).select(0, 0))},
          {p.used_domd ? "I^d_{t-1} (DOMD)" : "I_{t-1} (no masks: no DOMD)",
           image_to_bgr(p.lookup.select(0, b))},
          {"D^pr (depth prior)", colourise_depth(p.depth_prior.select(0, b))},
          {"D_t (DynamicDepth)", colourise_depth(p.depth.select(0, b))}};
      if (batch.depth_gt[b].defined()) {
        const int64_t W = batch.frames.size(4), H = batch.frames.size(3);
        tiles.push_back({"abs rel error of D_t (blue near, red far)",
                         error_map(p.depth.select(0, b), batch.depth_gt[b], eval, {0.25, W, H})});
      }
      PanelOptions po;
      po.columns = 1;
      write_png(dir + "/" + prefix + "_" + std::to_string(*written) + ".png",
                make_panel(tiles, po));
      ++*written;
    }
  };
}

}  // namespace dd::dynamicdepth

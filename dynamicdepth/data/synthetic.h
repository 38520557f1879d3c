// The synthetic street of dynamicdepth/synth (layout_version 1, synth.h), through the same
// interface as the real data sets:
//   ROOT/manifest.json                 sequences (name, frames, split), width, height, split lists,
//                                      dynamic_label_ids
//   ROOT/seq_NNN/rgb/NNNNNN.png        8-bit RGB
//   ROOT/seq_NNN/depth/NNNNNN.png      16-bit, metres x 256, 0 = invalid (sky)     (load_depth)
//   ROOT/seq_NNN/semantic/NNNNNN.png   8-bit Cityscapes label ids -> the masks S
//   ROOT/seq_NNN/masks/{V,O}_{prev,next}/NNNNNN.png   true V and O of target NNNNNN in the plane
//                                      of its previous / next frame (when the folder exists)
//   ROOT/seq_NNN/instance/NNNNNN.png   16-bit instance ids, with ROOT/seq_NNN/tracks.json's
//                                      "moving" flags -> Sample::moving
//   ROOT/seq_NNN/poses.txt             camera-to-world 3x4 per frame              (load_poses)
//   ROOT/seq_NNN/intrinsics.json       normalised fx, cx, fy, cy
// Nothing is cropped. The masks S come from the semantic maps with the manifest's dynamic label
// ids unless MaskOptions::dir points elsewhere; the true V / O fill the slots of offsets -1 / +1.
#pragma once

#include <string>
#include <vector>

#include "dynamicdepth/data/dataset.h"

namespace dd::data {

struct SyntheticOptions : DatasetOptions {
  std::string root;             // the folder holding manifest.json
  std::string split = "train";  // a key of the manifest's "split" (train | val | test), or "all"
  bool semantic_masks = true;   // S from semantic/ (when masks.dir is empty)
  bool true_occlusion = true;   // the renderer's V and O masks (when it wrote them)
  bool moving_masks = true;     // Sample::moving from instance/ and tracks.json (when there)
};

// Sample sequence "seq_NNN", frame = the frame number.
class SyntheticDataset : public Dataset {
 public:
  explicit SyntheticDataset(const SyntheticOptions& options);
  const std::vector<std::string>& sequences() const { return sequences_; }  // of the split

 private:
  SyntheticOptions sopt_;
  std::vector<std::string> sequences_;
};

}  // namespace dd::data

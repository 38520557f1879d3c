// The synthetic street: the project's embedded default data set (docs/DATA.md section 1).
//
// A street canyon (textured road with lane markings, kerbs, pavements, building facades at varying
// set-backs, poles, trees, parked vehicles, sky) with moving cars, pedestrians and cyclists, ray
// cast per pixel against analytic primitives. Every quantity the paper reasons about is known
// exactly: depth, ego-motion, each object's motion and the occlusion masks V and O (METHOD.md
// section 4). Depth and labels come from the ray through each pixel centre; colour from the same
// ray inside a surface (textures are band-limited by the pixel footprint) and from n x n jittered
// rays where the 3x3 neighbourhood crosses an edge. Hits beyond 250 m are sky (depth 0, label sky).
//
// Speed at 416x128 (measured on this 2-core machine while other jobs ran): 22 ms of CPU per frame
// with masks and PNG files (45 frames/s on one core), 56 frames/s on two cores with one other job
// running; the default 3000 frames then take about a minute. On a machine busy with other work,
// OMP_WAIT_POLICY=passive avoids OpenMP's spinning at the row loops' barriers (at a load of 4 it
// took 24 frames/s to 42 in our runs).
//
// Deterministic: the same options give the same bytes, whatever the thread count. The scene layout
// comes from a seeded std::mt19937_64 before rendering; textures and sub-pixel jitter are hash
// functions of position, so the parallel loops hold no random state.
//
// Layout written by render_dataset (layout_version 1), DIR = options.out_dir:
// clang-format off
//   DIR/manifest.json                 sequences, frame counts, size, seed, split, class ids
//   DIR/seq_NNN/poses.txt             per frame: camera-to-world 3x4, row-major (KITTI's form)
//   DIR/seq_NNN/intrinsics.json       normalised fx/W, cx/W, fy/H, cy/H and the pixel K
//   DIR/seq_NNN/tracks.json           per object: class, instance id, per-frame pose, velocity
//   DIR/seq_NNN/rgb/NNNNNN.png        8-bit RGB
//   DIR/seq_NNN/depth/NNNNNN.png      16-bit z-depth, metres x 256, 0 = invalid (sky): KITTI's
//   DIR/seq_NNN/semantic/NNNNNN.png   8-bit Cityscapes label *ids* (not train ids)
//   DIR/seq_NNN/instance/NNNNNN.png   16-bit instance id, unique per object in a sequence, 0 = none
//   DIR/seq_NNN/masks/{V,O}_{prev,next}/NNNNNN.png   8-bit 0/255, see below
// clang-format on
// The world frame of a sequence: x right, y down, z along the street, road surface at y = 0.
//
// The masks of target frame t against t' = t-1 (prev) or t+1 (next) live in the image plane of t'
// and are named by t (no prev masks for the first frame, no next masks for the last):
//   V_{t'}: pixels of t' that receive a dynamic-class point of frame t when t's points are carried
//     by the CAMERA motion only (objects frozen at their time-t poses), z-buffered against t's
//     other points. Computed exactly rather than by splatting: pixel q of t' receives the first
//     surface point along its ray (scene frozen at time t) that camera t sees; V(q) = that point
//     is of a dynamic class. This is the hole-free limit of DOMD's forward splat.
//   O_{t'} = S_{t'} and not V_{t'} and E_{t'}, where E_{t'}(q) = the point that q shows at t' is in
//     view of camera t and not hidden from it by the scene as it is at t'. E removes the pixels no
//     motion could explain (out of t's view, static parallax), so O is empty when nothing moves and
//     is exactly the disocclusion caused by object motion. The plain S and not V (what DOMD
//     computes) is semantic-derived: (semantic of t' is dynamic) and not V.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

namespace dd::synth {

// Cityscapes label ids (not train ids).
enum Label : uint8_t {
  kUnlabeled = 0,
  kRoad = 7,
  kSidewalk = 8,
  kBuilding = 11,
  kPole = 17,
  kTrafficSign = 20,
  kVegetation = 21,
  kSky = 23,
  kPerson = 24,
  kRider = 25,
  kCar = 26,
  kTruck = 27,
  kBus = 28,
  kBicycle = 33,
};
// person, rider, car, truck, bus, caravan, trailer, train, motorcycle, bicycle (ids 24-33).
inline bool is_dynamic_label(int id) {
  return id >= 24 && id <= 33;
}

// What a sequence contains. Counts are drawn uniformly in [min, max] per sequence; an object whose
// path would collide with the ego car or another object is redrawn a few times, then dropped.
struct SceneOptions {
  int moving_vehicles_min = 2, moving_vehicles_max = 6;  // oncoming and same-direction traffic
  double ego_speed_vehicle_prob = 0.5;  // a car ahead in the ego lane at exactly the ego speed
  double ego_speed_share = 0.2;         // share of the other same-direction traffic at ego speed
  int pedestrians_min = 1, pedestrians_max = 4;  // crossing the road or walking along a pavement
  int cyclists_min = 0, cyclists_max = 2;        // crossing or riding along the kerb
  double parked_min = 0.3, parked_max = 0.8;     // share of kerb-side parking slots taken
  double large_vehicle_prob = 0.12;              // a moving or parked vehicle is a truck or bus
};

struct SynthOptions {
  std::string out_dir = "data/synth";
  // The default set: 40 sequences x 75 frames at 416x128, 3000 frames (32 train, 4 val, 4 test
  // sequences), about 325 MB, about a minute on two free cores.
  int sequences = 40;
  int frames = 75;
  int width = 416, height = 128;
  uint64_t seed = 1;
  int supersample = 2;  // n x n jittered colour samples at edges (depth and labels: the centre)
  int threads = 0;      // OpenMP threads, 0 = the default
  bool write_masks = true;
  // Camera: normalised intrinsics (KITTI-like at 416x128), rate, height above the road, speed
  // range.
  double fx = 0.58, cx = 0.5, fy = 1.92, cy = 0.5;
  double fps = 10;
  double camera_height = 1.65;
  double speed_min = 5, speed_max = 15;  // m/s, drawn per sequence
  SceneOptions scene;
};

// Called after each frame, from the calling thread.
using ProgressCallback = std::function<void(int64_t frames_done, int64_t frames_total)>;

struct RenderSummary {
  int64_t frames = 0;
  double seconds = 0;
  double frames_per_second = 0;
};

// Renders options.sequences sequences into options.out_dir (created; existing files overwritten).
// Sequence i depends only on (seed, i, the options other than `sequences`), so a larger set extends
// a smaller one. Split: the last 10 % of the sequences (at least 1 when there are 2 or more) are
// test, the 10 % before them (at least 1 when there are 3 or more) val, the rest train.
RenderSummary render_dataset(const SynthOptions& options, const ProgressCallback& progress = {});

}  // namespace dd::synth

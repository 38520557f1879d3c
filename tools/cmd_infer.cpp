// ddepth infer: depth for an image pair, a folder of frames or a video, on the CPU.
// Per target frame it writes NAME_depth.png (magma), NAME_depth16.png (metres x 256), NAME.ply
// (coloured point cloud) and NAME_panel.png (I_{t-1}, I^d_{t-1}, D^pr, D_t, and the error map when
// ground truth is given). Masks are optional; without them DOMD is skipped (said once).
#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/file_io.h"
#include "core/ops.h"
#include "core/progress.h"
#include "dynamicdepth/checkpoint.h"
#include "dynamicdepth/data/image_io.h"
#include "dynamicdepth/model.h"
#include "dynamicdepth/visualize.h"
#include "geometry/ply.h"
#include "tools/commands.h"

namespace dd::tools {
namespace {

namespace fs = std::filesystem;

// Whether a file name ends in an image extension infer reads, in any case (.png, .JPG, ...).
bool is_frame_file(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg";
}

// File names in the order of the frames they number: runs of digits compare as numbers, so
// frame9 comes before frame10 (a plain string order would pair frame10 with frame1).
bool frame_order(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit(static_cast<unsigned char>(a[i])) &&
        std::isdigit(static_cast<unsigned char>(b[j]))) {
      size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      // Leading zeros aside, a longer run of digits is the larger number.
      size_t is = i, js = j;
      while (is + 1 < ie && a[is] == '0') ++is;
      while (js + 1 < je && b[js] == '0') ++js;
      const std::string na = a.substr(is, ie - is), nb = b.substr(js, je - js);
      if (na.size() != nb.size()) return na.size() < nb.size();
      if (na != nb) return na < nb;
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  if ((a.size() - i) != (b.size() - j)) return a.size() - i < b.size() - j;
  return a < b;  // equal up to leading zeros: any fixed order
}

// Normalised intrinsics from a JSON file: either a 3x3 matrix of normalised values (ManyDepth's
// test_sequence_intrinsics.json) or {"fx", "cx", "fy", "cy"}. Normalised means divided by the
// image's width (fx, cx) and height (fy, cy): a matrix in pixels is refused, since it would be
// read as a focal length hundreds of times too long and give a silently wrong point cloud.
geometry::Intrinsics read_intrinsics(const std::string& path) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw_error(path, ": bad JSON: ", e.what());
  }
  const auto number = [&](const nlohmann::json& v, const std::string& what) {
    DD_CHECK(v.is_number(), path, ": intrinsics: ", what, " must be a number, got ", v.dump());
    return v.get<double>();
  };
  geometry::Intrinsics k;
  if (j.is_array()) {
    DD_CHECK(
        j.size() == 3 && j[0].is_array() && j[0].size() == 3 && j[1].is_array() && j[1].size() == 3,
        path, ": intrinsics must be a 3x3 matrix of normalised values");
    k = {number(j[0][0], "[0][0] (fx)"), number(j[0][2], "[0][2] (cx)"),
         number(j[1][1], "[1][1] (fy)"), number(j[1][2], "[1][2] (cy)")};
  } else {
    DD_CHECK(j.is_object(), path, ": intrinsics must be a 3x3 matrix or {fx, cx, fy, cy}");
    for (const char* key : {"fx", "cx", "fy", "cy"}) {
      DD_CHECK(j.contains(key), path, ": intrinsics need a number '", key, "'");
    }
    k = {number(j["fx"], "fx"), number(j["cx"], "cx"), number(j["fy"], "fy"),
         number(j["cy"], "cy")};
  }
  DD_CHECK(k.fx > 0 && k.fy > 0, path, ": fx and fy must be positive");
  // A normalised focal length of 10 is a field of view of 5.7 degrees; a principal point outside
  // the image is not a camera's. Values beyond these are pixels, not fractions of the image.
  DD_CHECK(k.fx < 10 && k.fy < 10 && k.cx > 0 && k.cx < 1 && k.cy > 0 && k.cy < 1, path,
           ": intrinsics must be normalised (fx and cx divided by the image width, fy and cy by "
           "its height: fx, fy < 10 and 0 < cx, cy < 1), got fx ",
           k.fx, " cx ", k.cx, " fy ", k.fy, " cy ", k.cy);
  return k;
}

struct Frame {
  std::string name;  // output stem
  cv::Mat bgr;
  cv::Mat mask;  // CV_8UC1, empty when none
};

Tensor to_tensor(const cv::Mat& bgr, int64_t w, int64_t h) {
  Tensor t = Tensor::empty({1, 3, h, w});
  data::bgr_to_planar_rgb(bgr, w, h, t.data());
  return t;
}

Tensor mask_tensor(const cv::Mat& labels, int64_t w, int64_t h) {
  Tensor t = Tensor::empty({1, 1, h, w});
  data::labels_to_mask(labels, w, h, /*binary=*/true, {}, t.data());
  return t;
}

}  // namespace

Command add_infer(CLI::App& app) {
  struct Args {
    std::string checkpoint, out = "outputs/infer", folder, video, masks, intrinsics, gt;
    std::string conv_precision = "fp32";
    std::vector<std::string> pair;
    int64_t max_frames = 0;
    bool resize_each = false;
  };
  auto a = std::make_shared<Args>();
  app.add_option("--checkpoint", a->checkpoint, "trained weights (a training checkpoint)")
      ->required();
  app.add_option("--pair", a->pair, "two images: frame t-1 then frame t")->expected(2);
  app.add_option("--folder", a->folder,
                 "a folder of frames (.png, .jpg), in the order of the numbers in their names");
  app.add_option("--video", a->video, "a video file (OpenCV)");
  app.add_option("--masks", a->masks,
                 "folder of dynamic-object masks, NAME.png per frame (non-zero = dynamic)");
  app.add_option("--intrinsics", a->intrinsics,
                 "JSON of normalised intrinsics (3x3 or fx, cx, fy, cy); default KITTI-like");
  app.add_option("--gt", a->gt, "folder of 16-bit ground-truth depth PNGs (NAME.png) for errors");
  app.add_option("--max-frames", a->max_frames, "stop after this many target frames (0 = all)")
      ->capture_default_str()
      ->check(at_least(0));
  app.add_flag("--resize-each", a->resize_each,
               "accept frames of different sizes, each resized to the network's input as "
               "ManyDepth's test_simple.py does (for crops of one camera whose normalised "
               "intrinsics hold for all of them)");
  app.add_option("--out", a->out, "output folder")->capture_default_str();
  app.add_option("--conv-precision", a->conv_precision,
                 "fp32, or bf16: bfloat16 products in the convolutions (CPUs with AVX512-BF16; "
                 "docs/BENCHMARKS.md section 6)")
      ->capture_default_str();
  return [a]() {
    // Refuses a bad name or bf16 on a CPU without it before any work.
    const ConvPrecisionGuard precision(parse_conv_precision(a->conv_precision));
    const int sources = int(!a->pair.empty()) + int(!a->folder.empty()) + int(!a->video.empty());
    if (sources != 1) {
      std::fprintf(stderr, "ddepth infer: give exactly one of --pair, --folder, --video\n");
      return 2;
    }
    const dynamicdepth::Config config = dynamicdepth::checkpoint_config(a->checkpoint);
    Generator gen(0);
    dynamicdepth::DynamicDepthModel model(config, gen);
    dynamicdepth::load_model_weights(a->checkpoint, model);
    model.eval();
    const geometry::Intrinsics cam = a->intrinsics.empty()
                                         ? geometry::Intrinsics{0.58, 0.5, 1.92, 0.5}
                                         : read_intrinsics(a->intrinsics);
    const int64_t W = config.width, H = config.height;
    DD_CHECK(a->gt.empty() || fs::is_directory(a->gt), a->gt, ": --gt must be a folder");
    make_folder(a->out);

    // The frames, as (name, image) in order; masks by name when a folder is given.
    std::vector<std::string> paths = a->pair;
    if (!a->folder.empty()) {
      DD_CHECK(fs::is_directory(a->folder), a->folder, ": not a folder");
      for (const auto& e : fs::directory_iterator(a->folder)) {
        if (is_frame_file(e.path())) paths.push_back(e.path().string());
      }
      std::sort(paths.begin(), paths.end(), frame_order);
      DD_CHECK(paths.size() >= 2, a->folder, ": needs at least two frames, found ", paths.size());
      // The outputs are named by the frame's stem: two frames of one stem would write over each
      // other, and which of them is the other's neighbour is anyone's guess.
      std::map<std::string, std::string> by_stem;
      for (const std::string& p : paths) {
        const auto [it, fresh] = by_stem.emplace(fs::path(p).stem().string(), p);
        DD_CHECK(fresh, a->folder, ": two frames named ", it->first, " (", it->second, " and ", p,
                 "); keep one of them");
      }
    }
    cv::VideoCapture video;
    if (!a->video.empty()) {
      DD_CHECK(fs::exists(a->video), a->video, ": no such file");
      // FFmpeg first, then OpenCV's own Motion-JPEG reader; not CAP_ANY, whose GStreamer backend
      // prints pages of warnings for a file it cannot read before failing anyway.
      DD_CHECK(video.open(a->video, cv::CAP_FFMPEG) || video.open(a->video, cv::CAP_OPENCV_MJPEG),
               a->video, ": OpenCV cannot open this video (tried FFmpeg and Motion-JPEG)");
    }
    int64_t index = 0;
    cv::Size first_size;  // every frame of a run must have the first one's size
    std::string first_name;
    bool said_resized = false;
    std::string missing_mask;  // the first mask file that --masks did not have
    auto next_frame = [&](Frame& f) -> bool {
      if (video.isOpened()) {
        if (!video.read(f.bgr) || f.bgr.empty()) return false;
        char name[32];
        std::snprintf(name, sizeof(name), "frame_%06lld", static_cast<long long>(index++));
        f.name = name;
      } else {
        if (index >= static_cast<int64_t>(paths.size())) return false;
        const std::string& p = paths[index++];
        f.bgr = data::read_bgr8(p);
        f.name = fs::path(p).stem().string();
        // Frames of different sizes are not one camera's sequence: resizing each to the network's
        // input would pair them with one set of intrinsics and give a silently wrong depth,
        // unless the user says they are crops of one camera (--resize-each).
        if (first_name.empty()) {
          first_size = f.bgr.size();
          first_name = p;
        }
        DD_CHECK(a->resize_each || f.bgr.size() == first_size, p, ": frame is ", f.bgr.cols, "x",
                 f.bgr.rows, ", but ", first_name, " is ", first_size.width, "x", first_size.height,
                 " (--resize-each resizes each frame to the network's input, for crops of one "
                 "camera)");
        if (f.bgr.size() != first_size && !said_resized) {
          std::fprintf(stderr,
                       "ddepth infer: %s is %dx%d and %s %dx%d: each resized to %lldx%lld with "
                       "one set of intrinsics (--resize-each)\n",
                       first_name.c_str(), first_size.width, first_size.height, p.c_str(),
                       f.bgr.cols, f.bgr.rows, static_cast<long long>(W),
                       static_cast<long long>(H));
          said_resized = true;
        }
      }
      f.mask = cv::Mat();
      if (!a->masks.empty()) {
        const std::string mp = a->masks + "/" + f.name + ".png";
        if (fs::exists(mp)) {
          f.mask = data::read_labels(mp, "mask");
          DD_CHECK(f.mask.size() == f.bgr.size(), mp, ": mask is ", f.mask.cols, "x", f.mask.rows,
                   ", its frame ", f.bgr.cols, "x", f.bgr.rows);
        } else if (missing_mask.empty()) {
          missing_mask = mp;
        }
      }
      return true;
    };

    Frame prev, cur;
    DD_CHECK(next_frame(prev), "ddepth infer: no frames to read");
    bool said_no_masks = false;
    int64_t done = 0, without_gt = 0;
    std::string first_without_gt;
    double seconds = 0;
    // Target frames: all but the first; a video's count is OpenCV's estimate (0: unknown).
    int64_t targets = video.isOpened()
                          ? std::max<int64_t>(0, int64_t(video.get(cv::CAP_PROP_FRAME_COUNT)) - 1)
                          : int64_t(paths.size()) - 1;
    if (a->max_frames > 0) targets = targets > 0 ? std::min(targets, a->max_frames) : a->max_frames;
    std::unique_ptr<ProgressBar> bar;
    if (targets > 0) bar = std::make_unique<ProgressBar>("infer", targets, "frame");
    while ((a->max_frames == 0 || done < a->max_frames) && next_frame(cur)) {
      const Tensor I_prev = to_tensor(prev.bgr, W, H), I_t = to_tensor(cur.bgr, W, H);
      const bool masks = !prev.mask.empty() && !cur.mask.empty();
      if (!masks && !said_no_masks) {
        if (missing_mask.empty())
          std::fprintf(stderr, "ddepth infer: no masks for these frames: DOMD is skipped\n");
        else
          std::fprintf(stderr,
                       "ddepth infer: no mask %s: DOMD is skipped where a mask is missing\n",
                       missing_mask.c_str());
        said_no_masks = true;
      }
      const auto t0 = std::chrono::steady_clock::now();
      const dynamicdepth::Prediction p =
          model.predict(I_prev, I_t, masks ? mask_tensor(prev.mask, W, H) : Tensor(),
                        masks ? mask_tensor(cur.mask, W, H) : Tensor(), {cam});
      seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const std::string stem = a->out + "/" + cur.name;
      const Tensor depth = p.depth.select(0, 0);  // [1, H, W]
      dynamicdepth::write_png(stem + "_depth.png", dynamicdepth::colourise_depth(depth));
      dynamicdepth::write_depth_png16(stem + "_depth16.png", depth);
      geometry::write_ply(stem + ".ply", depth, I_t.select(0, 0), cam.K(W, H), true);
      std::vector<dynamicdepth::Tile> tiles = {
          {"I_{t-1}", dynamicdepth::image_to_bgr(I_prev.select(0, 0))},
          {p.used_domd ? "I^d_{t-1}" : "I_{t-1} (no DOMD)",
           dynamicdepth::image_to_bgr(p.lookup.select(0, 0))},
          {"D^pr", dynamicdepth::colourise_depth(p.depth_prior.select(0, 0))},
          {"D_t", dynamicdepth::colourise_depth(depth)}};
      if (!a->gt.empty()) {
        const std::string gp = a->gt + "/" + cur.name + ".png";
        if (fs::exists(gp)) {
          tiles.push_back(
              {"abs rel error", dynamicdepth::error_map(depth, dynamicdepth::read_depth_png16(gp),
                                                        {}, {0.25, W, H})});
        } else {
          if (without_gt == 0) first_without_gt = gp;
          ++without_gt;
        }
      }
      dynamicdepth::PanelOptions po;
      po.columns = 1;
      dynamicdepth::write_png(stem + "_panel.png", dynamicdepth::make_panel(tiles, po));
      std::swap(prev, cur);
      ++done;
      if (bar) bar->update(done);
    }
    if (bar) bar->finish();
    if (without_gt > 0) {
      std::fprintf(stderr,
                   "ddepth infer: %lld of %lld frames have no ground truth in %s (the first: %s); "
                   "their panels have no error map\n",
                   static_cast<long long>(without_gt), static_cast<long long>(done), a->gt.c_str(),
                   first_without_gt.c_str());
    }
    std::printf(
        "%lld frames at %lldx%lld: %.2f frames/s (network and DOMD, no I/O, %s convolutions); "
        "outputs in %s\n",
        static_cast<long long>(done), static_cast<long long>(W), static_cast<long long>(H),
        seconds > 0 ? done / seconds : 0.0, a->conv_precision.c_str(), a->out.c_str());
    return 0;
  };
}

}  // namespace dd::tools

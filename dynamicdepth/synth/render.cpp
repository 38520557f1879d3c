#include "dynamicdepth/synth/render.h"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "dynamicdepth/synth/texture.h"

namespace dd::synth {

namespace {

inline int nthreads(int threads) {
  return threads > 0 ? threads : omp_get_max_threads();
}

// Colour of the surface a ray hit: albedo (band-limited by the pixel footprint, from ray
// differentials) times ambient light (darkened near the ground) plus Lambertian sunlight. No
// shadows and no view-dependent terms: a point has the same colour from every viewpoint.
Color shade(const View& view, const Vector3d& d, bool ok, const Hit& h) {
  const Sequence& seq = view.seq;
  const Camera& cam = view.cam;
  if (!ok) return sky_color(seq.light, d, 1.0 / cam.fx);
  const Vector3d du = cam.R.col(0) / cam.fx, dv = cam.R.col(1) / cam.fy;
  TexInput in;
  in.p = h.pl;
  in.n = h.nl;
  Vector3d dl = d, dul = du, dvl = dv, nw = h.nl, pw = h.pl;
  const Posed* it = h.item >= 0 ? &view.snap.items[h.item] : nullptr;
  if (it && !it->identity) {
    const Matrix3d Rt = it->R.transpose();
    dl = Rt * d, dul = Rt * du, dvl = Rt * dv;
    nw = it->R * h.nl;
    pw = it->R * h.pl + it->p;
  }
  // dP/du = lambda (dd/du - (n . dd/du) / (n . d) d): how the hit moves on the tangent plane.
  double nd = h.nl.dot(dl);
  if (std::abs(nd) < 1e-6 * dl.norm()) nd = nd < 0 ? -1e-6 * dl.norm() : 1e-6 * dl.norm();
  in.dpdu = h.lambda * (dul - (h.nl.dot(dul) / nd) * dl);
  in.dpdv = h.lambda * (dvl - (h.nl.dot(dvl) / nd) * dl);
  Color a;
  float ao = 1.f;
  if (it) {
    const Primitive& p = it->obj->prims[h.prim];
    in.prim = &p;
    a = albedo(seq, seq.materials[p.material], in);
    ao = 0.72f + 0.28f * float(std::clamp(-pw.y() / 1.2, 0.0, 1.0));
  } else {
    in.ground_part = h.prim;
    a = ground_albedo(seq, in);
  }
  const float diff = float(std::max(0.0, nw.dot(seq.light.sun)));
  return a * (seq.light.ambient * ao + seq.light.sun_color * diff);
}

inline uint8_t to8(float c) {
  return uint8_t(std::clamp(c * 255.f + 0.5f, 0.f, 255.f));
}

}  // namespace

FrameBuffers render_frame(const View& view, int frame, int supersample, int threads) {
  const Camera& cam = view.cam;
  const int W = cam.W, H = cam.H, n = std::max(1, supersample);
  FrameBuffers fb;
  fb.W = W, fb.H = H;
  fb.rgb.assign(size_t(W) * H * 3, 0);
  fb.depth.assign(size_t(W) * H, 0.0);
  fb.label.assign(size_t(W) * H, kSky);
  fb.inst.assign(size_t(W) * H, 0);
  // Pass 1: the ray through every pixel centre (depth, labels, and a surface key per pixel).
  std::vector<Hit> centre(size_t(W) * H);
  std::vector<uint8_t> hit(size_t(W) * H, 0);
  std::vector<int64_t> key(size_t(W) * H, -1);
  const int nt = nthreads(threads);
  // Rows handed out dynamically: sky rows cost less than street rows, and on a busy machine a
  // preempted thread's rows go to the other (each pixel is computed alone: no effect on the
  // result).
#pragma omp parallel for schedule(dynamic, 2) num_threads(nt)
  for (int v = 0; v < H; ++v) {
    for (int u = 0; u < W; ++u) {
      const size_t q = size_t(v) * W + u;
      Hit& h = centre[q];
      if (!view.trace(u, v, 0, h)) continue;
      hit[q] = 1;
      fb.depth[q] = h.lambda;
      fb.label[q] = uint8_t(h.label);
      if (h.item >= 0) fb.inst[q] = view.snap.items[h.item].obj->instance;
      // One surface = one object, one primitive and (for box faces) one normal.
      const int face = int(std::lround(h.nl.x() + 2 * h.nl.y() + 4 * h.nl.z())) + 8;
      key[q] = ((int64_t(h.item) + 2) * 4096 + h.prim) * 32 + face;
    }
  }
  // Pass 2: colour. Textures are band-limited by the pixel footprint, so inside one surface the
  // centre sample already is the pixel's filtered colour; where the 3x3 neighbourhood of centre
  // hits is not one surface (an edge, a silhouette, a thin pole) the pixel takes n x n jittered
  // samples instead, one random point in each cell of the pixel square, from a hash of (pixel,
  // frame, cell) rather than a shared generator.
  const uint32_t jseed = uint32_t(view.seq.index) * 7919u + 17u;
#pragma omp parallel for schedule(dynamic, 2) num_threads(nt)
  for (int v = 0; v < H; ++v) {
    for (int u = 0; u < W; ++u) {
      const size_t q = size_t(v) * W + u;
      bool edge = false;
      for (int dv = -1; dv <= 1 && !edge; ++dv) {
        for (int du = -1; du <= 1 && !edge; ++du) {
          const int uu = std::clamp(u + du, 0, W - 1), vv = std::clamp(v + dv, 0, H - 1);
          edge = key[size_t(vv) * W + uu] != key[q];
        }
      }
      Color c;
      if (!edge || n == 1) {
        c = shade(view, cam.dir(u, v), hit[q] != 0, centre[q]);
      } else {
        c = Color::Zero();
        for (int j = 0; j < n; ++j) {
          for (int i = 0; i < n; ++i) {
            const int cell = (frame * 16 + j) * 16 + i;
            const double su = u - 0.5 + (i + hash01(u, v, cell, jseed)) / n;
            const double sv = v - 0.5 + (j + hash01(u, v, cell, jseed + 1)) / n;
            Hit h;
            const bool ok = view.trace(su, sv, 0, h);
            c += shade(view, cam.dir(su, sv), ok, h);
          }
        }
        c /= float(n * n);
      }
      for (int k = 0; k < 3; ++k) fb.rgb[3 * q + k] = to8(c[k]);
    }
  }
  return fb;
}

void occlusion_masks(const View& view_t, const Camera& cam_tp, const Snapshot& snap_tp,
                     const FrameBuffers& fb_tp, int threads, std::vector<uint8_t>& V,
                     std::vector<uint8_t>& O) {
  const Sequence& seq = view_t.seq;
  const int W = cam_tp.W, H = cam_tp.H;
  const View tp_scene_t(cam_tp, seq, view_t.snap);  // camera t' on the scene frozen at time t
  const View t_scene_tp(view_t.cam, seq, snap_tp);  // camera t on the scene as it is at t'
  V.assign(size_t(W) * H, 0);
  O.assign(size_t(W) * H, 0);
#pragma omp parallel for schedule(dynamic, 2) num_threads(nthreads(threads))
  for (int v = 0; v < H; ++v) {
    for (int u = 0; u < W; ++u) {
      const size_t q = size_t(v) * W + u;
      bool vq = false;
      // Pixel q of t' receives the first surface point along its ray (objects at their time-t
      // poses) that camera t sees; walk on past the surfaces t does not see. Only where some
      // dynamic-class object can project at all.
      if (tp_scene_t.tile_has_dynamic(u, v)) {
        const Vector3d d = cam_tp.dir(u, v);
        double lmin = 0;
        Hit h;
        for (int it = 0; it < 16 && tp_scene_t.trace(u, v, lmin, h, false); ++it) {
          if (view_t.sees(cam_tp.C + h.lambda * d)) {
            vq = is_dynamic_label(h.label);
            break;
          }
          lmin = h.lambda * (1 + 1e-9) + 1e-6;
        }
      }
      V[q] = vq ? 255 : 0;
      // O: dynamic at t', not received, and visible to camera t had nothing moved since t'.
      if (!vq && is_dynamic_label(fb_tp.label[q]) && fb_tp.depth[q] > 0) {
        const Vector3d X = cam_tp.C + fb_tp.depth[q] * cam_tp.dir(u, v);
        O[q] = t_scene_tp.sees(X) ? 255 : 0;
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Files.

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const char* label_name(int id) {
  switch (id) {
    case kRoad:
      return "road";
    case kSidewalk:
      return "sidewalk";
    case kBuilding:
      return "building";
    case kPole:
      return "pole";
    case kTrafficSign:
      return "traffic sign";
    case kVegetation:
      return "vegetation";
    case kSky:
      return "sky";
    case kPerson:
      return "person";
    case kRider:
      return "rider";
    case kCar:
      return "car";
    case kTruck:
      return "truck";
    case kBus:
      return "bus";
    case kBicycle:
      return "bicycle";
    default:
      return "unlabeled";
  }
}

std::string frame_name(int k) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%06d.png", k);
  return buf;
}

struct PngJob {
  std::string path;
  cv::Mat image;
};

void write_pngs(std::vector<PngJob>& jobs, int threads) {
  // zlib level 1: the files are 10-20 % larger than at the default and written several times
  // faster, which matters at tens of frames per second.
  const std::vector<int> params = {cv::IMWRITE_PNG_COMPRESSION, 1};
  std::vector<int> ok(jobs.size(), 1);
#pragma omp parallel for schedule(dynamic, 1) num_threads(nthreads(threads))
  for (int i = 0; i < int(jobs.size()); ++i)
    ok[i] = cv::imwrite(jobs[i].path, jobs[i].image, params);
  for (size_t i = 0; i < jobs.size(); ++i) {
    DD_CHECK(ok[i], "synth: could not write ", jobs[i].path);
  }
  jobs.clear();
}

void add_frame_jobs(const FrameBuffers& fb, const fs::path& dir, int k, std::vector<PngJob>& jobs) {
  const int W = fb.W, H = fb.H;
  const std::string name = frame_name(k);
  cv::Mat rgb(H, W, CV_8UC3), depth(H, W, CV_16UC1), sem(H, W, CV_8UC1), inst(H, W, CV_16UC1);
  for (int v = 0; v < H; ++v) {
    for (int u = 0; u < W; ++u) {
      const size_t q = size_t(v) * W + u;
      cv::Vec3b& px = rgb.at<cv::Vec3b>(v, u);
      px[0] = fb.rgb[3 * q + 2], px[1] = fb.rgb[3 * q + 1], px[2] = fb.rgb[3 * q];  // BGR
      const double d = std::round(fb.depth[q] * 256.0);
      depth.at<uint16_t>(v, u) = fb.depth[q] > 0 && d >= 1 && d <= 65535 ? uint16_t(d) : 0;
      sem.at<uint8_t>(v, u) = fb.label[q];
      inst.at<uint16_t>(v, u) = fb.inst[q];
    }
  }
  jobs.push_back({(dir / "rgb" / name).string(), rgb});
  jobs.push_back({(dir / "depth" / name).string(), depth});
  jobs.push_back({(dir / "semantic" / name).string(), sem});
  jobs.push_back({(dir / "instance" / name).string(), inst});
}

void add_mask_jobs(const std::vector<uint8_t>& V, const std::vector<uint8_t>& O, int W, int H,
                   const fs::path& dir, const char* which, int target, std::vector<PngJob>& jobs) {
  const std::string name = frame_name(target);
  jobs.push_back({(dir / "masks" / (std::string("V_") + which) / name).string(),
                  cv::Mat(H, W, CV_8UC1, const_cast<uint8_t*>(V.data())).clone()});
  jobs.push_back({(dir / "masks" / (std::string("O_") + which) / name).string(),
                  cv::Mat(H, W, CV_8UC1, const_cast<uint8_t*>(O.data())).clone()});
}

inline double r6(double x) {
  return std::round(x * 1e6) / 1e6;
}

json pose_3x4(const Matrix3d& R, const Vector3d& p) {
  json a = json::array();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) a.push_back(r6(R(i, j)));
    a.push_back(r6(p[i]));
  }
  return a;
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream f(path);
  DD_CHECK(f.good(), "synth: could not write ", path.string());
  f << text;
}

std::string split_of(int i, int n) {
  const int n_test = n >= 2 ? std::max(1, n / 10) : 0;
  const int n_val = n >= 3 ? std::max(1, n / 10) : 0;
  if (i >= n - n_test) return "test";
  if (i >= n - n_test - n_val) return "val";
  return "train";
}

std::string sequence_name(int i) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "seq_%03d", i);
  return buf;
}

// Renders and writes one sequence; tick() after every frame.
void render_sequence(const SynthOptions& opt, int index, const fs::path& dir,
                     const std::function<void()>& tick) {
  const Sequence seq = build_sequence(opt, index);
  const int M = seq.frames, W = opt.width, H = opt.height;
  for (const char* sub : {"rgb", "depth", "semantic", "instance"})
    fs::create_directories(dir / sub);
  if (opt.write_masks) {
    for (const char* sub : {"V_prev", "O_prev", "V_next", "O_next"}) {
      fs::create_directories(dir / "masks" / sub);
    }
  }
  std::vector<Camera> cams;
  std::vector<Snapshot> snaps;
  for (int k = 0; k < M; ++k) {
    cams.push_back(make_camera(seq, opt, k));
    snaps.push_back(snapshot_at(seq, seq.time(k)));
  }
  // Pixel counts per instance and frame, for tracks.json.
  std::vector<std::vector<int>> pixels(seq.objects.size() + 1, std::vector<int>(M, 0));
  std::vector<int> object_of(65536, -1);
  for (size_t i = 0; i < seq.objects.size(); ++i) {
    if (seq.objects[i].instance) object_of[seq.objects[i].instance] = int(i);
  }

  std::vector<PngJob> jobs;
  std::unique_ptr<View> prev_view;
  FrameBuffers prev_fb;
  std::vector<uint8_t> V, O;
  for (int k = 0; k < M; ++k) {
    auto view = std::make_unique<View>(cams[k], seq, snaps[k]);
    FrameBuffers fb = render_frame(*view, k, opt.supersample, opt.threads);
    for (uint16_t id : fb.inst) {
      if (id && object_of[id] >= 0) ++pixels[object_of[id]][k];
    }
    add_frame_jobs(fb, dir, k, jobs);
    if (opt.write_masks && k > 0) {
      occlusion_masks(*prev_view, cams[k], snaps[k], fb, opt.threads, V, O);  // target k-1, t' = k
      add_mask_jobs(V, O, W, H, dir, "next", k - 1, jobs);
      occlusion_masks(*view, cams[k - 1], snaps[k - 1], prev_fb, opt.threads, V, O);  // target k
      add_mask_jobs(V, O, W, H, dir, "prev", k, jobs);
    }
    write_pngs(jobs, opt.threads);
    prev_view = std::move(view);
    prev_fb = std::move(fb);
    if (tick) tick();
  }

  // poses.txt: camera-to-world, 3x4 row-major, one frame per line.
  std::string poses;
  for (int k = 0; k < M; ++k) {
    char buf[64];
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 4; ++j) {
        const double x = j < 3 ? cams[k].R(i, j) : cams[k].C[i];
        std::snprintf(buf, sizeof buf, "%s%.12g", (i || j) ? " " : "", x);
        poses += buf;
      }
    }
    poses += '\n';
  }
  write_text(dir / "poses.txt", poses);

  const Camera& c = cams[0];
  json intr = {{"width", W},
               {"height", H},
               {"fx", opt.fx},
               {"cx", opt.cx},
               {"fy", opt.fy},
               {"cy", opt.cy},
               {"K", {{c.fx, 0, c.cx}, {0, c.fy, c.cy}, {0, 0, 1}}},
               {"convention",
                "normalised fx/W, cx/W, fy/H, cy/H; pixel K = normalised x (W, H); pixel (u, v) is "
                "the integer column/row index, X = depth K^-1 [u v 1]"}};
  write_text(dir / "intrinsics.json", intr.dump(1) + "\n");

  json objects = json::array();
  for (size_t i = 0; i < seq.objects.size(); ++i) {
    const Object& o = seq.objects[i];
    if (!o.instance) continue;
    json poses_j = json::array(), vel = json::array();
    bool moves = false;
    for (int k = 0; k < M; ++k) {
      Matrix3d R;
      Vector3d p;
      seq.pose(o, seq.time(k), R, p);
      poses_j.push_back(pose_3x4(R, p));
      const Vector3d v = seq.velocity(o, seq.time(k));
      vel.push_back({r6(v.x()), r6(v.y()), r6(v.z())});
      moves = moves || v.squaredNorm() > 0;
    }
    json e = {{"instance", o.instance},
              {"class", o.label},
              {"class_name", label_name(o.label)},
              {"motion", o.tag},
              {"moving", moves},  // in some frame of the sequence
              {"local_bounds",
               {{"min", {r6(o.lo.x()), r6(o.lo.y()), r6(o.lo.z())}},
                {"max", {r6(o.hi.x()), r6(o.hi.y()), r6(o.hi.z())}}}},
              {"poses", poses_j},
              {"velocity", vel},
              {"pixels", pixels[i]}};
    if (o.rides) e["rides"] = o.rides;
    objects.push_back(e);
  }
  json ego_speed = json::array();
  for (int k = 0; k < M; ++k) ego_speed.push_back(r6(seq.ego.speed(seq.time(k))));
  json tracks = {{"sequence", sequence_name(index)},
                 {"frames", M},
                 {"fps", opt.fps},
                 {"ego_speed", ego_speed},
                 {"convention",
                  "poses: object-to-world 3x4 row-major per frame (object frame: x right, y down, "
                  "z forward, y = 0 on the ground); velocity in m/s, world, per frame; moving: "
                  "non-zero velocity in some frame; pixels: the instance's pixel count per frame"},
                 {"objects", objects}};
  write_text(dir / "tracks.json", tracks.dump() + "\n");
}

}  // namespace

RenderSummary render_dataset(const SynthOptions& opt, const ProgressCallback& progress) {
  DD_CHECK(opt.sequences >= 1, "synth: sequences must be >= 1, got ", opt.sequences);
  DD_CHECK(opt.frames >= 2, "synth: frames must be >= 2, got ", opt.frames);
  DD_CHECK(opt.width >= 8 && opt.height >= 8, "synth: size must be at least 8x8, got ", opt.width,
           "x", opt.height);
  DD_CHECK(opt.supersample >= 1 && opt.supersample <= 8,
           "synth: supersample must be in [1, 8], got ", opt.supersample);
  DD_CHECK(opt.fps > 0 && opt.speed_min > 0 && opt.speed_max >= opt.speed_min,
           "synth: need fps > 0 and 0 < speed_min <= speed_max, got fps ", opt.fps, ", speed ",
           opt.speed_min, "..", opt.speed_max);
  const fs::path root(opt.out_dir);
  fs::create_directories(root);
  const auto t0 = std::chrono::steady_clock::now();
  const int64_t total = int64_t(opt.sequences) * opt.frames;
  int64_t done = 0;
  json seqs = json::array(),
       split = {{"train", json::array()}, {"val", json::array()}, {"test", json::array()}};
  for (int i = 0; i < opt.sequences; ++i) {
    const std::string name = sequence_name(i), part = split_of(i, opt.sequences);
    render_sequence(opt, i, root / name, [&]() {
      ++done;
      if (progress) progress(done, total);
    });
    seqs.push_back({{"name", name}, {"frames", opt.frames}, {"split", part}});
    split[part].push_back(name);
  }
  json labels = json::object();
  for (int id : {kRoad, kSidewalk, kBuilding, kPole, kTrafficSign, kVegetation, kSky, kPerson,
                 kRider, kCar, kTruck, kBus, kBicycle}) {
    labels[label_name(id)] = id;
  }
  json manifest = {
      {"format", "dynamicdepth-synth"},
      {"layout_version", 1},
      {"seed", opt.seed},
      {"width", opt.width},
      {"height", opt.height},
      {"fps", opt.fps},
      {"supersample", opt.supersample},
      {"camera_height", opt.camera_height},
      {"speed_range", {opt.speed_min, opt.speed_max}},
      {"intrinsics", {{"fx", opt.fx}, {"cx", opt.cx}, {"fy", opt.fy}, {"cy", opt.cy}}},
      {"depth_scale", 256},
      {"frames_total", total},
      {"sequences", seqs},
      {"split", split},
      {"labels", labels},
      {"dynamic_label_ids", {24, 25, 26, 27, 28, 29, 30, 31, 32, 33}},
      {"files",
       {{"rgb", "seq_NNN/rgb/NNNNNN.png (8-bit RGB)"},
        {"depth", "seq_NNN/depth/NNNNNN.png (16-bit, z-depth m x 256, 0 = invalid)"},
        {"semantic", "seq_NNN/semantic/NNNNNN.png (8-bit Cityscapes label ids)"},
        {"instance", "seq_NNN/instance/NNNNNN.png (16-bit, 0 = none)"},
        {"masks",
         "seq_NNN/masks/{V,O}_{prev,next}/NNNNNN.png (8-bit 0/255): the masks of target frame "
         "NNNNNN in the image plane of its previous/next frame"},
        {"poses", "seq_NNN/poses.txt (camera-to-world 3x4 row-major per frame)"},
        {"intrinsics", "seq_NNN/intrinsics.json"},
        {"tracks", "seq_NNN/tracks.json"}}},
      {"world", "x right, y down, z along the street, road surface at y = 0"},
      {"masks",
       "V_t' = pixels of t' receiving a dynamic-class point of t carried by the camera motion only "
       "(z-buffered, exact); O_t' = dynamic at t' and not V_t' and seen by camera t had nothing "
       "moved (empty in a static scene); DOMD's plain S and not V = dynamic(semantic) and not V"}};
  write_text(root / "manifest.json", manifest.dump(1) + "\n");
  RenderSummary s;
  s.frames = total;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  s.frames_per_second = s.seconds > 0 ? total / s.seconds : 0;
  return s;
}

}  // namespace dd::synth

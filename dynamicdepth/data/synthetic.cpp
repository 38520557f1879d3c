#include "dynamicdepth/data/synthetic.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/error.h"

namespace dd::data {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::string frame_png(int64_t n) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%06lld.png", static_cast<long long>(n));
  return buf;
}

json read_json(const std::string& path, const std::string& what) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw_error("synthetic: ", what, " ", path, ": missing file");
  std::ifstream f(path);
  if (!f) throw_error("synthetic: ", what, " ", path, ": cannot be read");
  try {
    return json::parse(f);
  } catch (const std::exception& e) {
    throw_error("synthetic: ", what, " ", path, ": not valid JSON (", e.what(), ")");
  }
}

}  // namespace

SyntheticDataset::SyntheticDataset(const SyntheticOptions& o) : Dataset("synthetic", o), sopt_(o) {
  const fs::path root(o.root);
  const std::string mpath = (root / "manifest.json").string();
  const json m = read_json(mpath, "manifest");
  auto bad = [&](const std::string& why) { fail("manifest " + mpath + ": " + why); };
  if (m.contains("format") && m["format"] != "dynamicdepth-synth") {
    bad("format is " + m["format"].dump() + ", expected \"dynamicdepth-synth\"");
  }
  if (!m.contains("layout_version") || m["layout_version"] != 1) {
    bad("layout_version must be 1, got " +
        (m.contains("layout_version") ? m["layout_version"].dump() : std::string("none")));
  }
  for (const char* key : {"width", "height"}) {
    if (!m.contains(key) || !m[key].is_number_integer() || m[key].get<int64_t>() <= 0) {
      bad(std::string("needs a positive integer \"") + key + "\"");
    }
  }
  if (!m.contains("sequences") || !m["sequences"].is_array()) bad("needs a \"sequences\" array");
  const int64_t W = m["width"].get<int64_t>(), H = m["height"].get<int64_t>();

  std::map<std::string, int64_t> frames_of;
  std::vector<std::string> all;
  for (const json& s : m["sequences"]) {
    if (!s.contains("name") || !s["name"].is_string() || !s.contains("frames") ||
        !s["frames"].is_number_integer()) {
      bad("each sequence needs a \"name\" and a \"frames\" count, got " + s.dump());
    }
    frames_of[s["name"].get<std::string>()] = s["frames"].get<int64_t>();
    all.push_back(s["name"].get<std::string>());
  }
  if (o.split == "all") {
    sequences_ = all;
  } else {
    if (!m.contains("split") || !m["split"].contains(o.split) || !m["split"][o.split].is_array()) {
      std::string have;
      if (m.contains("split") && m["split"].is_object()) {
        for (const auto& [k, v] : m["split"].items()) have += (have.empty() ? "" : ", ") + k;
      }
      bad("no split \"" + o.split + "\" (has " + (have.empty() ? "none" : have) + ")");
    }
    for (const json& n : m["split"][o.split]) {
      if (!n.is_string())
        bad("split \"" + o.split + "\" must list sequence names, got " + n.dump());
      const std::string name = n.get<std::string>();
      if (!frames_of.count(name))
        bad("split \"" + o.split + "\" names " + name + ", not in sequences");
      sequences_.push_back(name);
    }
  }

  // S from the semantic maps with the renderer's dynamic ids, unless masks come from elsewhere.
  const bool semantic = o.masks.dir.empty() && o.semantic_masks;
  if (semantic) {
    options_.masks.format = MaskFormat::Labels;
    options_.masks.dynamic_ids = cityscapes_dynamic_label_ids();
    if (m.contains("dynamic_label_ids")) {
      const json& ids = m["dynamic_label_ids"];
      const bool integers =
          ids.is_array() &&
          std::all_of(ids.begin(), ids.end(), [](const json& v) { return v.is_number_integer(); });
      if (!integers) bad("\"dynamic_label_ids\" must be a list of integers, got " + ids.dump());
      options_.masks.dynamic_ids = ids.get<std::vector<int>>();
    }
  }

  std::error_code ec;
  for (const std::string& name : sequences_) {
    const fs::path dir = root / name;
    const std::string listed = "manifest " + mpath + " lists " + name + ", but ";
    if (!fs::is_directory(dir, ec)) fail(listed + "its folder " + dir.string() + " is missing");
    const int64_t n = frames_of[name];

    const std::string ipath = (dir / "intrinsics.json").string();
    if (!fs::is_regular_file(ipath, ec)) fail(listed + ipath + ": missing file");
    const json in = read_json(ipath, "intrinsics");
    for (const char* key : {"fx", "cx", "fy", "cy"}) {
      if (!in.contains(key) || !in[key].is_number()) {
        fail("intrinsics " + ipath + ": needs a number \"" + key + "\" (normalised)");
      }
    }
    const geometry::Intrinsics cam{in["fx"].get<double>(), in["cx"].get<double>(),
                                   in["fy"].get<double>(), in["cy"].get<double>()};

    std::vector<Eigen::Matrix4d> poses;
    const std::string ppath = (dir / "poses.txt").string();
    if (o.load_poses || (o.poses_if_present && fs::is_regular_file(ppath, ec))) {
      if (!fs::is_regular_file(ppath, ec)) fail(listed + ppath + ": missing file");
      std::ifstream f(ppath);
      int line_no = 0;
      for (std::string line; std::getline(f, line) && int64_t(poses.size()) < n;) {
        ++line_no;
        std::istringstream s(line);
        Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
        for (int i = 0; i < 3; ++i) {
          for (int j = 0; j < 4; ++j) {
            if (!(s >> T(i, j))) {
              fail("poses " + ppath + ": line " + std::to_string(line_no) +
                   " needs 12 numbers (camera-to-world 3x4, row-major)");
            }
          }
        }
        poses.push_back(T);
      }
      if (int64_t(poses.size()) < n) {
        fail("poses " + ppath + ": has " + std::to_string(poses.size()) +
             " poses, the manifest says " + std::to_string(n) + " frames");
      }
    }
    const bool occ = o.true_occlusion && fs::is_directory(dir / "masks", ec);

    // The instances that move: tracks.json's objects with "moving": true (and their "instance"
    // ids in instance/). Both must be there, or neither is used.
    std::vector<int> moving;
    const std::string tpath = (dir / "tracks.json").string();
    const bool with_moving =
        o.moving_masks && fs::is_directory(dir / "instance", ec) && fs::is_regular_file(tpath, ec);
    if (with_moving) {
      const json tracks = read_json(tpath, "tracks");
      if (!tracks.contains("objects") || !tracks["objects"].is_array())
        fail("tracks " + tpath + ": needs an \"objects\" array");
      for (const json& obj : tracks["objects"]) {
        if (!obj.contains("instance") || !obj["instance"].is_number_integer() ||
            !obj.contains("moving") || !obj["moving"].is_boolean()) {
          fail("tracks " + tpath + ": each object needs an integer \"instance\" and a boolean " +
               "\"moving\", got " + obj.dump().substr(0, 120));
        }
        if (obj["moving"].get<bool>()) moving.push_back(obj["instance"].get<int>());
      }
    }

    for (int64_t t = 0; t < n; ++t) {
      bool inside = true;
      for (int off : o.offsets) inside = inside && t + off >= 0 && t + off < n;
      if (!inside) continue;
      SampleSpec s;
      s.sequence = name;
      s.frame = t;
      s.image_width = W;
      s.image_height = H;
      s.crop_height = H;
      s.intrinsics = cam;
      s.size_source = "width x height of " + mpath;
      for (int off : o.offsets) {
        FrameSpec f;
        f.image = (dir / "rgb" / frame_png(t + off)).string();
        f.mask = semantic ? (dir / "semantic" / frame_png(t + off)).string()
                          : mask_path(o.root, f.image);
        if (occ && (off == -1 || off == 1)) {
          const std::string side = off == -1 ? "prev" : "next";
          f.true_V = (dir / "masks" / ("V_" + side) / frame_png(t)).string();
          f.true_O = (dir / "masks" / ("O_" + side) / frame_png(t)).string();
        }
        if (with_moving) f.instances = (dir / "instance" / frame_png(t + off)).string();
        s.frames.push_back(f);
        if (!poses.empty()) s.cam_to_world.push_back(poses[size_t(t + off)]);
      }
      s.moving_instances = moving;
      if (o.load_depth) {
        s.depth.kind = DepthKind::Png16;
        s.depth.path = (dir / "depth" / frame_png(t)).string();
        s.depth.width = W;
        s.depth.height = H;
      }
      specs_.push_back(std::move(s));
    }
  }
  if (specs_.empty()) {
    fail("manifest " + mpath + ": split \"" + o.split + "\" has no frame with all of its " +
         std::to_string(o.offsets.size()) + " neighbours");
  }
  validate();
}

}  // namespace dd::data

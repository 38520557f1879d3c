#include "nn/safetensors.h"

#include <algorithm>
#include <cstring>
#include <nlohmann/json.hpp>
#include <vector>

#include "core/file_io.h"

namespace dd::nn {

std::string serialize_safetensors(const StateDict& tensors, const Metadata& metadata) {
  nlohmann::json header = nlohmann::json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  uint64_t offset = 0;
  for (const auto& [name, t] : tensors) {
    const uint64_t bytes = static_cast<uint64_t>(t.numel()) * sizeof(float);
    header[name] = {
        {"dtype", "F32"}, {"shape", t.shape()}, {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
  }
  std::string json = header.dump();
  // Pad the header with spaces to a multiple of 8 so the data that follows is aligned.
  json.append((8 - (8 + json.size()) % 8) % 8, ' ');
  std::string out(8, '\0');
  const uint64_t n = json.size();
  for (int i = 0; i < 8; ++i) out[i] = static_cast<char>((n >> (8 * i)) & 0xff);
  out += json;
  out.reserve(out.size() + offset);
  for (const auto& [name, t] : tensors) {
    const Tensor c = t.detach().contiguous();
    out.append(reinterpret_cast<const char*>(c.data()), c.numel() * sizeof(float));
  }
  return out;
}

void save_safetensors(const std::string& path, const StateDict& tensors, const Metadata& metadata) {
  write_file_atomic(path, serialize_safetensors(tensors, metadata));
}

StateDict parse_safetensors(const std::string& bytes, const std::string& source,
                            Metadata* metadata) {
  DD_CHECK(bytes.size() >= 8, source, ": truncated safetensors file (", bytes.size(),
           " bytes, the header length alone needs 8)");
  uint64_t n = 0;
  for (int i = 0; i < 8; ++i)
    n |= static_cast<uint64_t>(static_cast<unsigned char>(bytes[i])) << (8 * i);
  DD_CHECK(n <= bytes.size() - 8, source, ": header length ", n, " exceeds the file size ",
           bytes.size(), " (truncated or not a safetensors file)");
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<int64_t>(n));
  } catch (const nlohmann::json::parse_error& e) {
    throw_error(source, ": bad safetensors header: not valid JSON (at byte ", e.byte, " of its ", n,
                ")");
  }
  DD_CHECK(header.is_object(), source, ": bad safetensors header: not a JSON object");
  const uint64_t data_size = bytes.size() - 8 - n;
  const char* data = bytes.data() + 8 + n;

  StateDict out;
  std::vector<std::pair<uint64_t, uint64_t>> ranges;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& name = it.key();
    const nlohmann::json& entry = it.value();
    if (name == "__metadata__") {
      DD_CHECK(entry.is_object(), source,
               ": bad safetensors header: __metadata__ is not a JSON object of strings");
      if (metadata != nullptr) {
        for (auto m = entry.begin(); m != entry.end(); ++m) {
          (*metadata)[m.key()] =
              m.value().is_string() ? m.value().get<std::string>() : m.value().dump();
        }
      }
      continue;
    }
    DD_CHECK(entry.is_object() && entry.contains("dtype") && entry.contains("shape") &&
                 entry.contains("data_offsets"),
             source, ": tensor '", name, "' needs dtype, shape and data_offsets in the header");
    const std::string dtype = entry["dtype"].is_string() ? entry["dtype"].get<std::string>() : "?";
    DD_CHECK(dtype == "F32", source, ": tensor '", name, "' has dtype ", dtype,
             "; only F32 is supported (convert with tools/convert_torch_weights.py)");
    // Integers only, each read as what it is: a size of 1.5 or "abc" is not truncated or wrapped.
    const auto integers = [&](const nlohmann::json& v, const char* what) {
      DD_CHECK(v.is_array(), source, ": tensor '", name, "': ", what,
               " must be a list of integers, got ", v.dump());
      std::vector<uint64_t> out;
      for (const auto& x : v) {
        DD_CHECK(x.is_number_unsigned(), source, ": tensor '", name, "': ", what,
                 " must be a list of integers >= 0, got ", v.dump());
        out.push_back(x.get<uint64_t>());
      }
      return out;
    };
    const std::vector<uint64_t> dims = integers(entry["shape"], "shape");
    const std::vector<uint64_t> offsets = integers(entry["data_offsets"], "data_offsets");
    DD_CHECK(offsets.size() == 2, source, ": tensor '", name, "': data_offsets needs 2 numbers");
    ranges.emplace_back(offsets[0], offsets[1]);
    const auto [begin, end] = ranges.back();
    DD_CHECK(begin <= end && end <= data_size, source, ": tensor '", name, "' data [", begin, ", ",
             end, ") lies outside the ", data_size, " data bytes (file truncated?)");
    // The size in floats, without overflow (2^62 x 2 floats would wrap to 0 bytes and pass the
    // size check below): at most 2^61 elements, whose bytes a uint64 holds.
    constexpr uint64_t kMaxElements = uint64_t(1) << 61;
    uint64_t numel = 1;
    for (uint64_t d : dims) {
      DD_CHECK(d == 0 || numel <= kMaxElements / d, source, ": tensor '", name, "' of shape ",
               nlohmann::json(dims).dump(), " has more than 2^61 elements");
      numel *= d;
    }
    const Shape shape(dims.begin(), dims.end());
    const uint64_t want = numel * sizeof(float);
    DD_CHECK(end - begin == want, source, ": tensor '", name, "' of shape ", shape_str(shape),
             " needs ", want, " bytes but its data_offsets span ", end - begin);
    Tensor t = Tensor::empty(shape);
    std::memcpy(t.data(), data + begin, want);
    out[name] = t;
  }
  std::sort(ranges.begin(), ranges.end());
  for (size_t i = 1; i < ranges.size(); ++i) {
    DD_CHECK(ranges[i].first >= ranges[i - 1].second, source,
             ": tensors overlap in the data section");
  }
  return out;
}

StateDict load_safetensors(const std::string& path, Metadata* metadata) {
  return parse_safetensors(read_file(path), path, metadata);
}

void load_weights(Module& module, const std::string& path) {
  module.load_state_dict(load_safetensors(path), path);
}

void save_weights(const Module& module, const std::string& path, const Metadata& metadata) {
  save_safetensors(path, module.state_dict(), metadata);
}

}  // namespace dd::nn

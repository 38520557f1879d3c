// safetensors: round trip, and every kind of bad file refused with the file and tensor named.
#include <catch2/catch.hpp>
#include <cstdio>
#include <filesystem>

#include "core/file_io.h"
#include "nn/safetensors.h"

using namespace dd;
using namespace dd::nn;

namespace {
std::string temp_path(const char* name) {
  return (std::filesystem::temp_directory_path() / name).string();
}
// A header and data built by hand, in the format's own words.
std::string file_with_header(const std::string& json, const std::string& data) {
  std::string out(8, '\0');
  const uint64_t n = json.size();
  for (int i = 0; i < 8; ++i) out[i] = static_cast<char>((n >> (8 * i)) & 0xff);
  return out + json + data;
}
}  // namespace

TEST_CASE("safetensors round trip keeps names, shapes, values and metadata", "[safetensors]") {
  StateDict sd;
  sd["a.weight"] = Tensor::arange(6).reshape({2, 3});
  sd["b"] = Tensor::full({}, 3.5f);
  const std::string path = temp_path("dd_roundtrip.safetensors");
  save_safetensors(path, sd, {{"format", "dd"}});
  Metadata meta;
  const StateDict back = load_safetensors(path, &meta);
  CHECK(meta.at("format") == "dd");
  REQUIRE(back.size() == 2);
  CHECK(back.at("a.weight").shape() == Shape{2, 3});
  CHECK(back.at("a.weight").to_vector() == std::vector<float>{0, 1, 2, 3, 4, 5});
  CHECK(back.at("b").item() == 3.5f);
  // The header length is a multiple of 8 so that data starts aligned; 8 + N + 7 * 4 bytes in all.
  const std::string bytes = read_file(path);
  uint64_t n = 0;
  for (int i = 0; i < 8; ++i)
    n |= static_cast<uint64_t>(static_cast<unsigned char>(bytes[i])) << (8 * i);
  CHECK(n % 8 == 0);
  CHECK(bytes.size() == 8 + n + 7 * sizeof(float));
  std::remove(path.c_str());
}

TEST_CASE("bad safetensors files are refused with a clear message", "[safetensors]") {
  StateDict sd;
  sd["w"] = Tensor::ones({4});
  const std::string good = serialize_safetensors(sd);
  CHECK_THROWS_WITH(parse_safetensors(good.substr(0, 5), "f.st"),
                    Catch::Contains("f.st: truncated safetensors file"));
  CHECK_THROWS_WITH(parse_safetensors(good.substr(0, good.size() - 4), "f.st"),
                    Catch::Contains("tensor 'w' data [0, 16) lies outside the 12 data bytes"));
  // A header (and data section) that must be refused with `message`.
  const auto refuses = [](const std::string& header, const std::string& data,
                          const std::string& message) {
    INFO(header);
    CHECK_THROWS_WITH(parse_safetensors(file_with_header(header, data), "f.st"),
                      Catch::Contains(message));
  };
  refuses("{not json", "", "f.st: bad safetensors header: not valid JSON (at byte 3 of");
  refuses(R"({"__metadata__":[1,2]})", "",
          "f.st: bad safetensors header: __metadata__ is not a JSON object of strings");
  // Sizes that are not integers, and sizes whose product overflows 64 bits (2^62 x 2 floats
  // would wrap to 0 bytes and pass the size check): refused, naming the tensor.
  refuses(R"({"w":{"dtype":"F32","shape":"abc","data_offsets":[0,4]}})", "abcd",
          "f.st: tensor 'w': shape must be a list of integers, got \"abc\"");
  refuses(R"({"w":{"dtype":"F32","shape":[1.5],"data_offsets":[0,4]}})", "abcd",
          "shape must be a list of integers >= 0, got [1.5]");
  refuses(R"({"w":{"dtype":"F32","shape":[4611686018427387904,2],"data_offsets":[0,0]}})", "",
          "tensor 'w' of shape [4611686018427387904,2] has more than 2^61 elements");
  refuses(R"({"w":{"dtype":"F16","shape":[2],"data_offsets":[0,4]}})", "abcd",
          "tensor 'w' has dtype F16; only F32 is supported");
  refuses(R"({"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", "abcdefgh",
          "tensor 'w' of shape [3] needs 12 bytes but its data_offsets span 8");
  std::string huge = good;
  huge[7] = 0x7f;  // header length far beyond the file
  CHECK_THROWS_WITH(parse_safetensors(huge, "f.st"), Catch::Contains("exceeds the file size"));
  CHECK_THROWS_WITH(load_safetensors("/nonexistent/x.safetensors"),
                    Catch::Contains("/nonexistent/x.safetensors: cannot open"));
}

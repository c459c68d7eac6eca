#include "tests/fuzz/fuzz_targets.h"

#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "data/calib.h"
#include "data/io_depth.h"
#include "runtime/error.h"
#include "runtime/safetensors.h"

namespace endodepth::fuzz {
namespace {

namespace fs = std::filesystem;

// One scratch file per extension and process, rewritten for every input and removed at exit.
class ScratchFiles {
 public:
  ~ScratchFiles() {
    std::error_code ec;
    for (const auto& p : made_) fs::remove(p, ec);
  }
  fs::path write(const std::string& ext, const std::uint8_t* data, std::size_t size) {
    const fs::path p = fs::temp_directory_path() / ("endodepth_fuzz_" + std::to_string(::getpid()) + ext);
    bool known = false;
    for (const auto& m : made_) known = known || m == p;
    if (!known) made_.push_back(p);
    std::ofstream f(p, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    f.close();
    if (!f) throw std::runtime_error("fuzz harness: cannot write " + p.string());  // not an Error: a finding
    return p;
  }

 private:
  std::vector<fs::path> made_;
};

fs::path scratch(const std::string& ext, const std::uint8_t* data, std::size_t size) {
  static ScratchFiles files;
  return files.write(ext, data, size);
}

std::string& rejection() {
  static std::string message;
  return message;
}

// Runs `parse` and treats endodepth::Error as the expected rejection of a bad file.
template <typename F>
int expectOnlyError(F&& parse) {
  rejection().clear();
  try {
    parse();
  } catch (const Error& e) {
    rejection() = e.what();
  }
  return 0;
}

std::string le64(std::uint64_t v) {
  std::string s(8, '\0');
  for (int i = 0; i < 8; ++i) s[i] = static_cast<char>((v >> (8 * i)) & 0xff);
  return s;
}

std::string floats(std::initializer_list<float> v, bool big_endian = false) {
  std::string s(v.size() * 4, '\0');
  std::size_t i = 0;
  for (float f : v) {
    std::uint32_t u;
    std::memcpy(&u, &f, 4);
    if (big_endian) u = __builtin_bswap32(u);
    std::memcpy(s.data() + 4 * i++, &u, 4);
  }
  return s;
}

std::vector<std::string> pfmSeeds() {
  return {"Pf\n3 2\n-1\n" + floats({1, 2, 3, 4, 5, 6}),
          "PF\n2 1\n1.0\n" + floats({0.5f, -1, 2, 3, 1e30f, 0}, true), "Pf 1 1 -0.5\n" + floats({7})};
}

std::vector<std::string> safetensorsSeeds() {
  auto file = [](std::string header, const std::string& data) {
    while ((8 + header.size()) % 8 != 0) header.push_back(' ');
    return le64(header.size()) + header + data;
  };
  const std::string data = floats({1, 2, 3, 4, 5, 6}) + le64(42);
  return {file(R"({"__metadata__":{"format":"pt"},"a":{"dtype":"F32","shape":[2,3],"data_offsets":[0,24]},)"
               R"("b":{"dtype":"I64","shape":[1],"data_offsets":[24,32]}})",
               data),
          file(R"({"s":{"dtype":"F64","shape":[],"data_offsets":[0,8]},"u":{"dtype":"U8","shape":[2,2,2],)"
               R"("data_offsets":[8,16]}})",
               le64(0x3ff0000000000000ull) + le64(0x0102030405060708ull))};
}

std::vector<std::string> calibJsonSeeds() {
  return {
      R"({"fx": 1000.5, "fy": 1000.5, "cx": 640, "cy": 512, "baseline_mm": 4.2, "doffs": 0, "width": 1280,)"
      R"( "height": 1024, "R1": [[1,0,0],[0,1,0],[0,0,1]], "R2": [[1,0,0],[0,1,0],[0,0,1]],)"
      R"( "P1": [[1000,0,640,0],[0,1000,512,0],[0,0,1,0]], "P2": [[1000,0,640,-4200],[0,1000,512,0],[0,0,1,0]],)"
      R"( "Q": [[1,0,0,-640],[0,1,0,-512],[0,0,0,1000],[0,0,0.238,0]], "note": "fuzz seed"})",
      R"({"K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]], "baseline": 0.54})",
      R"({"K_rectified_cropped": [[700,0,300],[0,700,200],[0,0,1]], "baseline_mm": 5.5,)"
      R"( "image_size_wh": [640, 480]})"};
}

std::vector<std::string> stereoCalibSeeds() {
  auto yamlMat = [](const char* key, int rows, int cols, const char* data) {
    return std::string(key) + ": !!opencv-matrix\n   rows: " + std::to_string(rows) +
           "\n   cols: " + std::to_string(cols) + "\n   dt: d\n   data: [ " + data + " ]\n";
  };
  const std::string yaml =
      std::string("%YAML:1.0\n---\n") + yamlMat("R", 3, 3, "1, 0, 0, 0, 1, 0, 0, 0, 1") +
      yamlMat("T", 3, 1, "-4.0, 0.0, 0.0") + yamlMat("M1", 3, 3, "1000, 0, 640, 0, 1000, 512, 0, 0, 1") +
      yamlMat("D1", 1, 5, "0, 0, 0, 0, 0") + yamlMat("M2", 3, 3, "1000, 0, 640, 0, 1000, 512, 0, 0, 1") +
      yamlMat("D2", 1, 5, "0, 0, 0, 0, 0") + "image_size: [ 1024, 1280 ]\n";
  auto jsonMat = [](const char* key, int rows, int cols, const char* data) {
    return std::string("\"") + key +
           "\": {\"type_id\": \"opencv-matrix\", \"rows\": " + std::to_string(rows) +
           ", \"cols\": " + std::to_string(cols) + ", \"dt\": \"d\", \"data\": [" + data + "]}";
  };
  const std::string json = "{\n" + jsonMat("K1", 3, 3, "1000, 0, 640, 0, 1000, 512, 0, 0, 1") + ",\n" +
                           jsonMat("D1", 1, 4, "0.1, 0, 0, 0") + ",\n" +
                           jsonMat("K2", 3, 3, "1000, 0, 640, 0, 1000, 512, 0, 0, 1") + ",\n" +
                           jsonMat("D2", 1, 4, "0, 0, 0, 0") + ",\n" + jsonMat("R", 3, 1, "0.01, 0, 0") +
                           ",\n" + jsonMat("T", 1, 3, "-4, 0.1, 0") + "\n}\n";
  auto xmlMat = [](const char* key, int rows, int cols, const char* data) {
    return std::string("<") + key + " type_id=\"opencv-matrix\"><rows>" + std::to_string(rows) +
           "</rows><cols>" + std::to_string(cols) + "</cols><dt>d</dt><data>" + data + "</data></" + key +
           ">\n";
  };
  const std::string xml =
      "<?xml version=\"1.0\"?>\n<opencv_storage>\n" + xmlMat("M1", 3, 3, "1000 0 640 0 1000 512 0 0 1") +
      xmlMat("D1", 5, 1, "0 0 0 0 0") + xmlMat("M2", 3, 3, "1000 0 640 0 1000 512 0 0 1") +
      xmlMat("D2", 5, 1, "0 0 0 0 0") + xmlMat("R", 3, 3, "1 0 0 0 1 0 0 0 1") + xmlMat("T", 3, 1, "-4 0 0") +
      "</opencv_storage>\n";
  return {yaml, json, xml};
}

std::vector<std::string> middleburySeeds() {
  return {
      "cam0=[1758.23 0 953.34; 0 1758.23 552.29; 0 0 1]\ncam1=[1758.23 0 953.34; 0 1758.23 552.29; 0 0 1]\n"
      "doffs=0\nbaseline=111.53\nwidth=1920\nheight=1080\nndisp=290\nisint=0\nvmin=75\nvmax=262\n",
      "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n"
      "cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\ndoffs=131.111\nbaseline=193.001\n"};
}

std::vector<std::string> hamlynSeeds() {
  return {"391.656525 0.000000 165.964371\n0.000000 426.835144 154.498138\n0.000000 0.000000 1.000000\n",
          "[383.1, 0, 155.2, 0; 0, 383.1, 124.6, 0; 0, 0, 1, 0]", "fx fy cx cy: 500 501 320.5 240.25"};
}

}  // namespace

int fuzzPfm(const std::uint8_t* data, std::size_t size) {
  const fs::path p = scratch(".pfm", data, size);
  return expectOnlyError([&] { (void)data::readPfm(p); });
}

int fuzzSafetensors(const std::uint8_t* data, std::size_t size) {
  const fs::path p = scratch(".safetensors", data, size);
  return expectOnlyError([&] {
    const SafetensorsFile f = readSafetensors(p);
    // What the loaders do next: the values as floats (an Error for dtypes that do not convert).
    for (const auto& [name, t] : f.tensors) {
      try {
        (void)t.toFloat();
      } catch (const Error&) {
      }
    }
  });
}

int fuzzCalibJson(const std::uint8_t* data, std::size_t size) {
  const fs::path p = scratch(".json", data, size);
  return expectOnlyError([&] { (void)data::readCalibJson(p); });
}

int fuzzStereoCalib(const std::uint8_t* data, std::size_t size) {
  // FileStorage picks YAML, JSON or XML from the content, so one extension covers the three.
  const fs::path p = scratch(".yaml", data, size);
  return expectOnlyError([&] { (void)data::loadStereoCalib(p); });
}

int fuzzMiddleburyCalib(const std::uint8_t* data, std::size_t size) {
  const fs::path p = scratch(".txt", data, size);
  return expectOnlyError([&] { (void)data::loadMiddleburyCalib(p); });
}

int fuzzHamlynIntrinsics(const std::uint8_t* data, std::size_t size) {
  const fs::path p = scratch(".intrinsics.txt", data, size);
  return expectOnlyError([&] { (void)data::loadHamlynIntrinsics(p); });
}

const std::string& lastRejection() {
  return rejection();
}

const std::vector<Target>& targets() {
  static const std::vector<Target> all = {
      {"pfm", fuzzPfm, pfmSeeds},
      {"safetensors", fuzzSafetensors, safetensorsSeeds},
      {"calib_json", fuzzCalibJson, calibJsonSeeds},
      {"stereo_calib", fuzzStereoCalib, stereoCalibSeeds},
      {"middlebury_calib", fuzzMiddleburyCalib, middleburySeeds},
      {"hamlyn_intrinsics", fuzzHamlynIntrinsics, hamlynSeeds},
  };
  return all;
}

const Target* findTarget(const std::string& name) {
  for (const auto& t : targets()) {
    if (name == t.name) return &t;
  }
  return nullptr;
}

}  // namespace endodepth::fuzz

#include "tests/robustness/fixture.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>
#include <vector>

#include "runtime/safetensors.h"
#include "tests/support/cli_run.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif
#ifndef ENDODEPTH_ROBUSTNESS_DIR
#define ENDODEPTH_ROBUSTNESS_DIR "/tmp/endodepth_robustness"
#endif

namespace endodepth::robustness {
namespace {

constexpr const char* kVersion = "fixture-v1";  // bump when the fixture's content changes

std::string readBytes(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  if (!f) throw std::runtime_error("robustness fixture: cannot read " + p.string());
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

void writeBytes(const fs::path& p, const std::string& bytes) {
  fs::create_directories(p.parent_path());
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!f) throw std::runtime_error("robustness fixture: cannot write " + p.string());
}

std::uint64_t fnv1a(const std::string& bytes) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : bytes) h = (h ^ c) * 1099511628211ull;
  return h;
}

// CRC-32 of PNG chunks (ISO 3309), bitwise.
std::uint32_t crc32(const unsigned char* p, std::size_t n) {
  std::uint32_t c = 0xffffffffu;
  for (std::size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
  }
  return c ^ 0xffffffffu;
}

void putBe32(std::string& s, std::size_t at, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) s[at + i] = static_cast<char>((v >> (24 - 8 * i)) & 0xff);
}

void run(const std::string& args) {
  const auto r = endodepth::testing::runCli(ENDODEPTH_BINARY, args);
  if (r.status != 0)
    throw std::runtime_error("robustness fixture: `endodepth " + args + "` failed:\n" + r.out);
}

std::string yamlMat(const char* key, int rows, int cols, const std::string& data) {
  return fmt::format("{}: !!opencv-matrix\n   rows: {}\n   cols: {}\n   dt: d\n   data: [ {} ]\n", key, rows,
                     cols, data);
}

std::string stereoYaml(const std::string& d1) {
  return "%YAML:1.0\n---\n" + yamlMat("R", 3, 3, "1, 0, 0, 0, 1, 0, 0, 0, 1") +
         yamlMat("T", 3, 1, "-4.0, 0, 0") + yamlMat("M1", 3, 3, "200, 0, 80, 0, 200, 64, 0, 0, 1") + d1 +
         yamlMat("M2", 3, 3, "200, 0, 80, 0, 200, 64, 0, 0, 1") + yamlMat("D2", 1, 5, "0, 0, 0, 0, 0");
}

std::string safetensorsBytes(const std::string& header, const std::string& data) {
  std::string h = header;
  while ((8 + h.size()) % 8 != 0) h.push_back(' ');
  std::string out(8, '\0');
  const std::uint64_t n = h.size();
  std::memcpy(out.data(), &n, 8);
  return out + h + data;
}

void build(const fs::path& f) {
  fs::remove_all(f);
  fs::create_directories(f);
  // A small synthetic dataset with GT, and weights of the right architecture.
  run(fmt::format("synth --out {}/s --size 160x128 --count 2 --seed 77 --quiet --kind laparoscopy",
                  f.string()));
  run(fmt::format("init-weights --out {}/w.safetensors", f.string()));
  fs::copy_file(f / "s/left/000000.png", f / "left.png");
  fs::copy_file(f / "s/right/000000.png", f / "right.png");
  fs::copy_file(f / "s/calib.json", f / "calib.json");
  fs::copy_file(f / "s/depth/000000.exr", f / "gt.exr");
  fs::copy_file(f / "s/depth/000000.exr", f / "pred.exr");

  // Images: truncated, a corrupt chunk (libpng reports a CRC error), a header claiming 100000x100000 pixels,
  // too small for STTR-light, of another size than the left view, a folder, and not an image at all.
  const std::string png = readBytes(f / "left.png");
  writeBytes(f / "trunc.png", png.substr(0, 200));
  {
    std::string bad = png;
    const std::size_t idat = bad.find("IDAT");
    bad[idat + 40] = static_cast<char>(bad[idat + 40] ^ 0x5a);
    writeBytes(f / "crc.png", bad);
  }
  {
    std::string huge = png;  // IHDR: length(4) "IHDR"(4) at 8, width at 16, height at 20, CRC at 29
    putBe32(huge, 16, 100000);
    putBe32(huge, 20, 100000);
    putBe32(huge, 29, crc32(reinterpret_cast<const unsigned char*>(huge.data()) + 12, 17));
    writeBytes(f / "huge.png", huge);
  }
  cv::imwrite((f / "small.png").string(), cv::Mat(64, 64, CV_8UC3, cv::Scalar(40, 80, 120)));
  cv::imwrite((f / "other_size.png").string(), cv::Mat(120, 160, CV_8UC3, cv::Scalar(40, 80, 120)));
  fs::create_directories(f / "folder.png");
  writeBytes(f / "text.png", "this is not an image\n");

  // Weights: truncated, garbage, a header length beyond the file, bad JSON, offsets of 1e30, negative shape,
  // a NaN, a gradient file (names and shapes of weights), the weights of another model.
  const std::string w = readBytes(f / "w.safetensors");
  writeBytes(f / "trunc.safetensors", w.substr(0, w.size() / 2));
  {
    std::string g(256, '\0');
    for (std::size_t i = 0; i < g.size(); ++i) g[i] = static_cast<char>((i * 2654435761u) >> 13);
    writeBytes(f / "garbage.safetensors", g);
  }
  {
    std::string h(16, '\0');
    const std::uint64_t n = 1ull << 60;
    std::memcpy(h.data(), &n, 8);
    writeBytes(f / "hugehdr.safetensors", h);
  }
  writeBytes(f / "badjson.safetensors", safetensorsBytes("{\"a\": [1, 2", ""));
  writeBytes(f / "offsets.safetensors",
             safetensorsBytes(R"({"x":{"dtype":"F32","shape":[32],"data_offsets":[0,1e30]}})",
                              std::string(128, '\0')));
  writeBytes(
      f / "negshape.safetensors",
      safetensorsBytes(R"({"x":{"dtype":"F32","shape":[-4],"data_offsets":[0,16]}})", std::string(16, '\0')));
  writeBytes(f / "othermodel.safetensors",
             safetensorsBytes(R"({"fc.weight":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})",
                              std::string(8, '\0')));
  {
    SafetensorsFile st = readSafetensors(f / "w.safetensors");
    HostTensor& t =
        st.tensors.begin()->second.dtype == "F32" ? st.tensors.begin()->second : st.tensors.rbegin()->second;
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(t.data.data(), &nan, sizeof nan);
    writeSafetensors(f / "nan.safetensors", st);
    SafetensorsFile g = readSafetensors(f / "w.safetensors");
    g.metadata["content"] = "gradients";
    writeSafetensors(f / "grad.safetensors", g);
  }
  fs::create_directories(f / "folder.safetensors");

  // Rectified calibrations (calib.json): doffs 1e30, a negative focal length, not JSON, a missing key, another
  // image size.
  const nlohmann::json calib = nlohmann::json::parse(readBytes(f / "calib.json"));
  auto variant = [&](const char* name, const std::function<void(nlohmann::json&)>& edit) {
    nlohmann::json j = calib;
    edit(j);
    writeBytes(f / name, j.dump(2));
  };
  variant("calib_doffs.json", [](nlohmann::json& j) { j["doffs"] = 1e30; });
  variant("calib_fx.json", [](nlohmann::json& j) { j["fx"] = -5.0; });
  variant("calib_nofx.json", [](nlohmann::json& j) { j.erase("fx"); });
  variant("calib_size.json", [](nlohmann::json& j) {
    j["width"] = 320;
    j["height"] = 256;
  });
  writeBytes(f / "calib_text.json", "fx = 200\n");

  // Raw stereo calibrations for rectify: valid, empty, a distortion vector whose data do not match its size,
  // not YAML.
  writeBytes(f / "stereo.yaml", stereoYaml(yamlMat("D1", 1, 5, "0, 0, 0, 0, 0")));
  writeBytes(f / "empty.yaml", "");
  writeBytes(f / "dcount.yaml", stereoYaml(yamlMat("D1", 1, 5, "0, 0, 0, 0")));
  writeBytes(f / "dthree.yaml", stereoYaml(yamlMat("D1", 1, 3, "0, 0, 0")));
  writeBytes(f / "garbage.yaml", "%YAML:1.0\n---\nM1: [unclosed\n");

  // Depth maps: all NaN, truncated PFM, a PFM header of 70000x70000, truncated EXR, another size.
  {
    std::string pfm = "Pf\n160 128\n-1\n";
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::string data(160 * 128 * sizeof(float), '\0');
    for (std::size_t i = 0; i < 160 * 128; ++i) std::memcpy(data.data() + i * 4, &nan, 4);
    writeBytes(f / "nan.pfm", pfm + data);
    writeBytes(f / "trunc.pfm", pfm + data.substr(0, 1000));
    writeBytes(f / "hugehdr.pfm", "Pf\n70000 70000\n-1\n" + std::string(64, '\0'));
    writeBytes(f / "notpfm.pfm", "P6\n2 2\n255\n");
    std::string small = "Pf\n16 16\n-1\n" + std::string(16 * 16 * 4, '\0');
    writeBytes(f / "small.pfm", small);
  }
  writeBytes(f / "trunc.exr", readBytes(f / "gt.exr").substr(0, 100));

  // Datasets with one bad frame (the second): a missing right view, truncated GT, a right view of another size,
  // GT without a single valid pixel.
  auto dataset = [&](const char* name) {
    fs::copy(f / "s", f / name, fs::copy_options::recursive);
    return f / name;
  };
  fs::remove(dataset("ds_noright") / "right/000001.png");
  {
    const fs::path d = dataset("ds_truncgt");
    const std::string exr = readBytes(d / "depth/000001.exr");
    writeBytes(d / "depth/000001.exr", exr.substr(0, exr.size() / 3));
  }
  fs::copy_file(f / "other_size.png", dataset("ds_size") / "right/000001.png",
                fs::copy_options::overwrite_existing);
  {
    const fs::path d = dataset("ds_nangt");
    for (const char* sub : {"depth", "disparity"})
      for (const auto& e : fs::directory_iterator(d / sub)) fs::remove(e.path());
    const std::string nanpfm = readBytes(f / "nan.pfm");
    for (const char* id : {"000000", "000001"}) {
      writeBytes(d / "disparity" / fmt::format("{}.pfm", id), nanpfm);
      writeBytes(d / "depth" / fmt::format("{}.pfm", id), nanpfm);
    }
  }

  // A folder of the user's that no command may replace.
  writeBytes(f / "userdir/notes.txt", "my notes\n");
}

}  // namespace

std::map<std::string, std::uint64_t> hashTree(const fs::path& dir) {
  std::map<std::string, std::uint64_t> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (auto it = fs::recursive_directory_iterator(dir); it != fs::recursive_directory_iterator(); ++it) {
    const std::string rel = fs::relative(it->path(), dir).string();
    if (rel == "lock" || rel.rfind("ready", 0) == 0) continue;
    out[rel] = it->is_regular_file() ? fnv1a(readBytes(it->path())) : 0;
  }
  return out;
}

const fs::path& fixtureDir() {
  static const fs::path dir = [] {
    const fs::path root(ENDODEPTH_ROBUSTNESS_DIR);
    fs::create_directories(root);
    const int fd = ::open((root / "lock").c_str(), O_CREAT | O_RDWR, 0644);
    if (fd < 0) throw std::runtime_error("robustness fixture: cannot open the lock in " + root.string());
    ::flock(fd, LOCK_EX);
    const fs::path f = root / "fixture", ready = root / (std::string("ready-") + kVersion);
    bool ok = false;
    std::error_code ec;
    if (fs::exists(ready, ec)) {
      nlohmann::json saved = nlohmann::json::parse(readBytes(ready), nullptr, false);
      const auto now = hashTree(f);
      ok = !saved.is_discarded() && saved.size() == now.size();
      if (ok) {
        for (const auto& [k, v] : now) ok = ok && saved.contains(k) && saved[k].get<std::uint64_t>() == v;
      }
    }
    if (!ok) {
      fs::remove(ready, ec);
      build(f);
      nlohmann::json j = nlohmann::json::object();
      for (const auto& [k, v] : hashTree(f)) j[k] = v;
      writeBytes(ready, j.dump());
    }
    ::flock(fd, LOCK_UN);
    ::close(fd);
    return f;
  }();
  return dir;
}

}  // namespace endodepth::robustness

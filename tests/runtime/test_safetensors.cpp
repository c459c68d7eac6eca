// safetensors reading and atomic writing.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "runtime/error.h"
#include "runtime/safetensors.h"

namespace fs = std::filesystem;

namespace endodepth {
namespace {

fs::path tempFile(const std::string& name) {
  return fs::temp_directory_path() / ("endodepth_st_" + std::to_string(::getpid()) + "_" + name);
}

TEST(Safetensors, RoundTripKeepsNamesShapesValuesAndMetadata) {
  SafetensorsFile f;
  f.tensors["b.weight"] = HostTensor::fromFloat({1.5f, -2.0f, 3.25f, 0.0f, 5.0f, 6.0f}, {2, 3});
  f.tensors["a.scalar"] = HostTensor::fromFloat({7.0f}, {});
  f.metadata["format"] = "pt";
  const fs::path p = tempFile("roundtrip.safetensors");
  writeSafetensors(p, f);
  const SafetensorsFile g = readSafetensors(p);
  ASSERT_EQ(g.tensors.size(), 2u);
  EXPECT_EQ(g.at("b.weight").shape, (Shape{2, 3}));
  EXPECT_EQ(g.at("b.weight").toFloat(), (std::vector<float>{1.5f, -2.0f, 3.25f, 0.0f, 5.0f, 6.0f}));
  EXPECT_EQ(g.at("a.scalar").shape, Shape{});
  EXPECT_EQ(g.at("a.scalar").toDouble(), std::vector<double>{7.0});
  EXPECT_EQ(g.metadata.at("format"), "pt");
  // Nothing temporary is left beside it.
  for (const auto& e : fs::directory_iterator(p.parent_path())) {
    EXPECT_EQ(e.path().string().find(p.string() + ".tmp"), std::string::npos) << e.path();
  }
  fs::remove(p);
}

TEST(Safetensors, OverwriteIsAtomicAndKeepsTheOldFileOnFailure) {
  const fs::path p = tempFile("atomic.safetensors");
  SafetensorsFile f;
  f.tensors["x"] = HostTensor::fromFloat({1.0f}, {1});
  writeSafetensors(p, f);
  SafetensorsFile bad;
  HostTensor t = HostTensor::fromFloat({1.0f, 2.0f}, {2});
  t.shape = {3};  // inconsistent: refused before anything is written
  bad.tensors["x"] = t;
  EXPECT_THROW(writeSafetensors(p, bad), Error);
  EXPECT_EQ(readSafetensors(p).at("x").toFloat(), std::vector<float>{1.0f});
  fs::remove(p);
}

TEST(Safetensors, BadFilesGiveErrorsNamingThem) {
  const fs::path p = tempFile("bad.safetensors");
  auto expectError = [&](const std::string& bytes, const std::string& needle) {
    std::ofstream(p, std::ios::binary) << bytes;
    try {
      readSafetensors(p);
      ADD_FAILURE() << "no error for " << needle;
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
      EXPECT_NE(msg.find(needle), std::string::npos) << msg;
    }
  };
  expectError("abc", "shorter than 8 bytes");
  expectError(std::string("\xff\x00\x00\x00\x00\x00\x00\x00", 8) + "{}", "header length");
  const std::string hdr = R"({"x":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})";
  std::string len(8, '\0');
  len[0] = static_cast<char>(hdr.size());
  expectError(len + hdr + std::string(8, '\0'), "outside the 8 bytes of data");
  for (const auto& [h, needle] :
       {std::pair<std::string, std::string>{R"({"x":{"dtype":"F32","shape":[4],"data_offsets":[0,1e30]}})",
                                            "must be two integers >= 0"},
        {R"({"x":{"dtype":"F32","shape":[4],"data_offsets":[-16,0]}})", "must be two integers >= 0"},
        {R"({"x":{"dtype":"F32","shape":[-4],"data_offsets":[0,16]}})", "dimensions must be integers >= 0"},
        {R"({"x":{"dtype":"F32","shape":[1099511627776,1099511627776],"data_offsets":[0,16]}})",
         "too large"}}) {
    std::string l(8, '\0');
    l[0] = static_cast<char>(h.size());
    expectError(l + h + std::string(16, '\0'), needle);
  }
  fs::create_directories(tempFile("folder.safetensors"));
  try {
    readSafetensors(tempFile("folder.safetensors"));
    ADD_FAILURE() << "a folder was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("is a folder"), std::string::npos) << e.what();
  }
  fs::remove(tempFile("folder.safetensors"));
  const std::string junk = "{not json";
  len[0] = static_cast<char>(junk.size());
  expectError(len + junk, "bad safetensors header");
  EXPECT_THROW(readSafetensors(tempFile("missing.safetensors")), Error);
  fs::remove(p);
}

TEST(Safetensors, MissingTensorNameIsNamed) {
  SafetensorsFile f;
  f.path = "weights.safetensors";
  try {
    f.at("backbone.conv.weight");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("backbone.conv.weight"), std::string::npos);
  }
}

}  // namespace
}  // namespace endodepth

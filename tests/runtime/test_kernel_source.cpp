// Kernel file lookup and #include resolution.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "runtime/error.h"
#include "runtime/kernel_source.h"

namespace fs = std::filesystem;

namespace endodepth {
namespace {

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() / ("endodepth_ks_" + std::to_string(::getpid()) + "_" +
                                         ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  const fs::path& path() const { return path_; }
  void write(const std::string& name, const std::string& text) const {
    fs::create_directories((path_ / name).parent_path());
    std::ofstream(path_ / name) << text;
  }

 private:
  fs::path path_;
};

TEST(KernelSource, ExpandsIncludesOnceWithLineDirectives) {
  TempDir d;
  d.write("a.cl", "#include \"b.h\"\n#include \"sub/c.h\"\nkernel void k() {}\n");
  d.write("b.h", "#define B 1\n#include \"sub/c.h\"\n");
  d.write("sub/c.h", "#define C 2\n");
  const KernelSource src = loadKernelSource(d.path() / "a.cl");
  EXPECT_EQ(src.files.size(), 3u);
  // c.h appears once even though included twice.
  const auto first = src.text.find("#define C 2");
  ASSERT_NE(first, std::string::npos);
  EXPECT_EQ(src.text.find("#define C 2", first + 1), std::string::npos);
  EXPECT_NE(src.text.find("#define B 1"), std::string::npos);
  EXPECT_NE(src.text.find("kernel void k() {}"), std::string::npos);
  EXPECT_NE(src.text.find("#line 3 \"a.cl\""), std::string::npos) << src.text;
  EXPECT_EQ(src.text.find("#include"), std::string::npos) << "every include is expanded";
}

TEST(KernelSource, MissingIncludeNamesFileAndLine) {
  TempDir d;
  d.write("a.cl", "// x\n#include \"nope.h\"\n");
  try {
    loadKernelSource(d.path() / "a.cl");
    FAIL();
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("a.cl:2"), std::string::npos) << msg;
    EXPECT_NE(msg.find("nope.h"), std::string::npos) << msg;
  }
}

TEST(KernelSource, IncludeCycleIsAnError) {
  TempDir d;
  d.write("a.cl", "#include \"b.h\"\n");
  d.write("b.h", "#include \"a.cl\"\n");
  EXPECT_THROW(loadKernelSource(d.path() / "a.cl"), Error);
}

TEST(KernelSource, EnvironmentOverridesSearchPath) {
  TempDir d;
  d.write("only_here.cl", "kernel void k() {}\n");
  ::setenv("ENDODEPTH_KERNELS", d.path().c_str(), 1);
  EXPECT_EQ(kernelSearchPath().front(), d.path());
  EXPECT_EQ(findKernelFile("only_here.cl"), d.path() / "only_here.cl");
  // The project's own kernels are still found further down the path.
  EXPECT_NO_THROW(findKernelFile("elementwise.cl"));
  ::setenv("ENDODEPTH_KERNELS", (d.path() / "missing").c_str(), 1);
  EXPECT_THROW(kernelSearchPath(), Error);
  ::unsetenv("ENDODEPTH_KERNELS");
}

TEST(KernelSource, MissingKernelFileListsSearchPath) {
  try {
    findKernelFile("does_not_exist.cl");
    FAIL();
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("does_not_exist.cl"), std::string::npos);
    EXPECT_NE(msg.find("ENDODEPTH_KERNELS"), std::string::npos);
  }
}

}  // namespace
}  // namespace endodepth

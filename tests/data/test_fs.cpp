// data/fs.h: refusing outputs that would overwrite inputs, and output folders written whole or not at all.
#include <gtest/gtest.h>

#include <fstream>

#include "data/fs.h"
#include "runtime/error.h"
#include "tests/data/data_test_util.h"

namespace endodepth::data {
namespace {

using test::ScratchDir;

void touch(const fs::path& p, const std::string& text = "x") {
  fs::create_directories(p.parent_path());
  std::ofstream(p) << text;
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

TEST(DataFs, RefuseOverwriteSeesThroughSpellingsAndLinks) {
  ScratchDir d;
  touch(d / "a.png");
  fs::create_directories(d / "sub");
  fs::create_symlink(d / "a.png", d / "link.png");
  ENDODEPTH_EXPECT_ERROR(refuseOverwrite(d / "a.png", "--out", {{d / "a.png", "--in"}}), "--out", "--in",
                         "overwrite");
  ENDODEPTH_EXPECT_ERROR(refuseOverwrite(d / "sub/../a.png", "--out", {{d / "a.png", "--in"}}), "same file");
  ENDODEPTH_EXPECT_ERROR(refuseOverwrite(d / "link.png", "--out", {{d / "a.png", "--in"}}), "same file");
  EXPECT_NO_THROW(refuseOverwrite(d / "b.png", "--out", {{d / "a.png", "--in"}, {"", "--unused"}}));
}

TEST(DataFs, RefuseOutputDirHoldingAnInput) {
  ScratchDir d;
  touch(d / "in/left.png");
  ENDODEPTH_EXPECT_ERROR(refuseOutputDir(d / "in", "--out", {{d / "in/left.png", "--left"}}), "--out",
                         "holds", "--left");
  ENDODEPTH_EXPECT_ERROR(refuseOutputDir(d.path(), "--out", {{d / "in/left.png", "--left"}}), "holds");
  ENDODEPTH_EXPECT_ERROR(refuseOutputDir(d / "in", "--out", {{d / "in", "--data"}}), "holds --data");
  EXPECT_NO_THROW(refuseOutputDir(d / "in/out", "--out", {{d / "in/left.png", "--left"}}));
  EXPECT_NO_THROW(refuseOutputDir(d / "input", "--out", {{d / "in/left.png", "--left"}}));  // a prefix only
}

TEST(DataFs, StagedDirAppearsOnlyOnCommit) {
  ScratchDir d;
  {
    StagedDir s(d / "out", "infer");
    touch(s.path() / "a.txt");
    EXPECT_FALSE(fs::exists(d / "out"));
    EXPECT_EQ(s.final(), d / "out");
    s.commit();
  }
  EXPECT_EQ(slurp(d / "out/a.txt"), "x");
  EXPECT_EQ(slurp(d / "out/.endodepth-output"), "infer\n");
  std::size_t entries = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(d.path())) ++entries;
  EXPECT_EQ(entries, 1u) << "no partial or old folder is left";
}

TEST(DataFs, StagedDirWithoutCommitLeavesNothingAndKeepsTheEarlierResult) {
  ScratchDir d;
  {
    StagedDir s(d / "out", "eval");
    touch(s.path() / "metrics.json", "old");
    s.commit();
  }
  {
    StagedDir s(d / "out", "eval");
    touch(s.path() / "metrics.json", "new, but the run failed");
  }  // no commit: an error
  EXPECT_EQ(slurp(d / "out/metrics.json"), "old");
  std::size_t entries = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(d.path())) ++entries;
  EXPECT_EQ(entries, 1u);
}

TEST(DataFs, StagedDirReplacesItsOwnCommandsOutputWhole) {
  ScratchDir d;
  {
    StagedDir s(d / "out", "eval");
    touch(s.path() / "frames/0000/x.png");
    touch(s.path() / "metrics.json", "old");
    s.commit();
  }
  {
    StagedDir s(d / "out/", "eval");  // a trailing separator names the same folder
    touch(s.path() / "metrics.json", "new");
    s.commit();
  }
  EXPECT_EQ(slurp(d / "out/metrics.json"), "new");
  EXPECT_FALSE(fs::exists(d / "out/frames")) << "stale results of the earlier run are gone";
}

TEST(DataFs, StagedDirRemovesWhatKilledRunsLeft) {
  ScratchDir d;
  touch(d / ".out.partial-999999999/a.txt");  // no such process
  touch(d / ".out.old-999999999/b.txt");
  const std::string live = ".out.partial-1";  // pid 1 is alive: its partial folder is kept
  touch(d / live / "d.txt");
  StagedDir s(d / "out", "infer");
  EXPECT_FALSE(fs::exists(d / ".out.partial-999999999"));
  EXPECT_FALSE(fs::exists(d / ".out.old-999999999"));
  EXPECT_TRUE(fs::exists(d / live));
}

TEST(DataFs, StagedDirRefusesFoldersItDidNotWrite) {
  ScratchDir d;
  touch(d / "mine/notes.txt");
  ENDODEPTH_EXPECT_ERROR(StagedDir(d / "mine", "infer"), "not empty", "was not written by endodepth");
  EXPECT_EQ(slurp(d / "mine/notes.txt"), "x");
  {
    StagedDir s(d / "ev", "eval");
    s.commit();
  }
  ENDODEPTH_EXPECT_ERROR(StagedDir(d / "ev", "infer"), "holds the output of `eval`");
  touch(d / "file");
  ENDODEPTH_EXPECT_ERROR(StagedDir(d / "file", "infer"), "not a folder");
  fs::create_directories(d / "empty");
  EXPECT_NO_THROW(StagedDir(d / "empty", "infer"));
}

}  // namespace
}  // namespace endodepth::data

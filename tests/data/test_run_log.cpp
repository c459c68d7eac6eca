// Progress lines and run logs.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "data/run_log.h"

namespace endodepth::data {
namespace {

TEST(Progress, Durations) {
  EXPECT_EQ(Progress::formatDuration(42.4), "42s");
  EXPECT_EQ(Progress::formatDuration(748), "12m28s");
  EXPECT_EQ(Progress::formatDuration(11100), "3h05m");
  EXPECT_EQ(Progress::formatDuration(NAN), "?");
}

TEST(Progress, PrintsStepValuesRateAndEta) {
  ::testing::internal::CaptureStderr();
  Progress p(10, 0, 0.0);
  p.update(5, {{"loss", 0.125}});
  const std::string out = ::testing::internal::GetCapturedStderr();
  EXPECT_NE(out.find("step 5/10"), std::string::npos) << out;
  EXPECT_NE(out.find("loss 0.125"), std::string::npos) << out;
  EXPECT_NE(out.find("ETA"), std::string::npos) << out;
}

TEST(CsvLog, ResumeKeepsRowsUpToTheStepAndDropsTheRest) {
  const auto path =
      std::filesystem::temp_directory_path() / ("endodepth_log_" + std::to_string(::getpid()) + ".csv");
  {
    CsvLog log(path, {"step", "loss", "mae"});
    for (int s = 1; s <= 6; ++s) log.row({static_cast<double>(s), 1.0 / s, s % 3 == 0 ? 2.0 * s : NAN});
  }
  std::ofstream(path, std::ios::app) << "7,0.14";  // a torn last line, as a killed run leaves
  {
    CsvLog log(path, {"step", "loss", "mae"}, 4);  // resumed from the checkpoint of step 4
    log.row({5, 0.2, NAN});
  }
  const auto [header, rows] = CsvLog::read(path);
  EXPECT_EQ(header, (std::vector<std::string>{"step", "loss", "mae"}));
  ASSERT_EQ(rows.size(), 5u);
  EXPECT_EQ(rows[3][0], 4);
  EXPECT_EQ(rows[2][2], 6);
  EXPECT_TRUE(std::isnan(rows[0][2]));
  EXPECT_EQ(rows[4][0], 5);
  EXPECT_DOUBLE_EQ(rows[4][1], 0.2);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace endodepth::data

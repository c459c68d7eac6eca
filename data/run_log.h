// What long-running commands (training) show and keep: progress lines with rate and time left, and a CSV log of
// every logged step that survives a resume.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

namespace endodepth::data {

// "step 120/1000  loss 0.1234  l1 0.0567  0.85 s/step  ETA 12m28s" on stderr, at most every `interval_s` seconds
// (and always for the first and the last step). Rates count only steps done by this process.
class Progress {
 public:
  // `unit` names what is counted ("step", "frame").
  Progress(std::int64_t total, std::int64_t start_step, double interval_s = 2.0, std::string unit = "step");
  void update(std::int64_t step, const std::vector<std::pair<std::string, double>>& values);
  static std::string formatDuration(double seconds);  // "45s", "12m28s", "3h05m"

 private:
  std::int64_t total_, start_;
  double interval_;
  std::string unit_;
  std::chrono::steady_clock::time_point t0_, last_;
  bool printed_ = false;
};

// A CSV file with a header; every row is flushed. Opening an existing log for a resumed run keeps the rows whose
// first column (the step) is <= `keep_until_step` and drops the rest (rewritten atomically), so a resumed run's
// log reads as the uninterrupted run's.
class CsvLog {
 public:
  CsvLog(std::filesystem::path path, std::vector<std::string> columns, std::int64_t keep_until_step = -1);
  // One row; missing trailing values are left empty, non-finite values are written as "nan".
  void row(const std::vector<double>& values);
  const std::filesystem::path& path() const { return path_; }
  // Reads a log back: header and rows (empty cells as NaN).
  static std::pair<std::vector<std::string>, std::vector<std::vector<double>>> read(
      const std::filesystem::path& p);

 private:
  std::filesystem::path path_;
  std::vector<std::string> columns_;
};

}  // namespace endodepth::data

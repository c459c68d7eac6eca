#include "data/run_log.h"

#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>

#include "data/fs.h"
#include "runtime/error.h"

namespace fs = std::filesystem;

namespace endodepth::data {

Progress::Progress(std::int64_t total, std::int64_t start_step, double interval_s, std::string unit)
    : total_(total),
      start_(start_step),
      interval_(interval_s),
      unit_(std::move(unit)),
      t0_(std::chrono::steady_clock::now()),
      last_(t0_) {}

std::string Progress::formatDuration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const auto t = static_cast<long long>(std::lround(s));
  if (t < 60) return fmt::format("{}s", t);
  if (t < 3600) return fmt::format("{}m{:02d}s", t / 60, t % 60);
  return fmt::format("{}h{:02d}m", t / 3600, (t % 3600) / 60);
}

void Progress::update(std::int64_t step, const std::vector<std::pair<std::string, double>>& values) {
  const auto now = std::chrono::steady_clock::now();
  const bool last = step >= total_;
  if (printed_ && !last && std::chrono::duration<double>(now - last_).count() < interval_) return;
  printed_ = true;
  last_ = now;
  const double elapsed = std::chrono::duration<double>(now - t0_).count();
  const double done = static_cast<double>(step - start_);
  const double per_step = done > 0 ? elapsed / done : NAN;
  std::string line = fmt::format("{} {}/{}", unit_, step, total_);
  for (const auto& [k, v] : values) line += fmt::format("  {} {:.4g}", k, v);
  if (done > 0) {
    line += per_step >= 1.0 ? fmt::format("  {:.2f} s/{}", per_step, unit_)
                            : fmt::format("  {:.1f} {}/s", 1.0 / per_step, unit_);
    line += fmt::format("  ETA {}", formatDuration(per_step * static_cast<double>(total_ - step)));
  }
  std::fprintf(stderr, "%s\n", line.c_str());
  std::fflush(stderr);
}

CsvLog::CsvLog(fs::path path, std::vector<std::string> columns, std::int64_t keep_until_step)
    : path_(std::move(path)), columns_(std::move(columns)) {
  std::string kept;
  bool have_header = false;
  if (keep_until_step >= 0 && fs::exists(path_)) {
    std::ifstream in(path_);
    std::string line;
    while (std::getline(in, line)) {
      if (!have_header) {
        kept += line + "\n";
        have_header = true;
        continue;
      }
      const auto comma = line.find(',');
      try {
        if (std::stoll(line.substr(0, comma)) <= keep_until_step) kept += line + "\n";
      } catch (const std::exception&) {
        // a torn last line of a killed run: dropped
      }
    }
  }
  if (!have_header) {
    for (std::size_t i = 0; i < columns_.size(); ++i) kept += (i ? "," : "") + columns_[i];
    kept += "\n";
  }
  data::writeFileAtomic(path_, kept);
}

void CsvLog::row(const std::vector<double>& values) {
  std::ofstream out(path_, std::ios::app);
  if (!out) throw Error(fmt::format("{}: cannot append to the log", path_.string()));
  for (std::size_t i = 0; i < columns_.size(); ++i) {
    if (i) out << ',';
    if (i < values.size()) {
      if (std::isfinite(values[i])) {
        out << fmt::format("{:.9g}", values[i]);
      } else {
        out << "nan";
      }
    }
  }
  out << '\n';
  out.flush();
  if (!out) throw Error(fmt::format("{}: write failed", path_.string()));
}

std::pair<std::vector<std::string>, std::vector<std::vector<double>>> CsvLog::read(const fs::path& p) {
  std::ifstream in(p);
  if (!in) throw Error(fmt::format("{}: cannot read the log", p.string()));
  std::vector<std::string> header;
  std::vector<std::vector<double>> rows;
  std::string line;
  bool first = true;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string cell;
    if (first) {
      while (std::getline(ss, cell, ',')) header.push_back(cell);
      first = false;
      continue;
    }
    std::vector<double> r;
    while (std::getline(ss, cell, ',')) {
      try {
        r.push_back(cell.empty() || cell == "nan" ? std::numeric_limits<double>::quiet_NaN()
                                                  : std::stod(cell));
      } catch (const std::exception&) {
        r.push_back(std::numeric_limits<double>::quiet_NaN());
      }
    }
    rows.push_back(std::move(r));
  }
  return {header, rows};
}

}  // namespace endodepth::data

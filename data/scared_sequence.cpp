#include "data/scared_sequence.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <tuple>
#include <utility>

#include "data/archive.h"
#include "data/io_depth.h"
#include "data/rectify.h"
#include "data/stereo_video.h"
#include "runtime/error.h"

namespace endodepth::data {

namespace {

bool isFile(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}

// Every number of a (nested) JSON array, in order.
void flatten(const nlohmann::json& j, std::vector<double>& out) {
  if (j.is_array()) {
    for (const auto& e : j) flatten(e, out);
  } else if (j.is_number()) {
    out.push_back(j.get<double>());
  } else {
    throw Error("expected numbers");
  }
}

cv::Mat matOf(const nlohmann::json& calib, const char* key, int rows, int cols_or_any,
              const std::string& what) {
  if (!calib.contains(key)) throw Error(fmt::format("{}: \"camera-calibration\" has no \"{}\"", what, key));
  std::vector<double> v;
  try {
    flatten(calib.at(key), v);
  } catch (const Error&) {
    throw Error(fmt::format("{}: \"camera-calibration\" \"{}\" is not an array of numbers", what, key));
  }
  const int n = static_cast<int>(v.size());
  if (cols_or_any > 0 ? n != rows * cols_or_any : n == 0) {
    throw Error(fmt::format("{}: \"camera-calibration\" \"{}\" holds {} numbers, expected {}", what, key, n,
                            cols_or_any > 0 ? fmt::format("{}", rows * cols_or_any) : std::string("some")));
  }
  return cv::Mat(v, true).reshape(1, cols_or_any > 0 ? rows : 1);
}

StereoCalib calibOfJson(const nlohmann::json& c, const std::string& what) {
  StereoCalib s;
  s.source = what;
  s.M1 = matOf(c, "KL", 3, 3, what);
  s.D1 = matOf(c, "DL", 1, 0, what);
  s.M2 = matOf(c, "KR", 3, 3, what);
  s.D2 = matOf(c, "DR", 1, 0, what);
  s.R = matOf(c, "R", 1, 0, what);
  if (s.R.total() == 3) {
    cv::Mat rot;
    cv::Rodrigues(s.R.reshape(1, 3), rot);
    s.R = rot;
  } else if (s.R.total() == 9) {
    s.R = s.R.reshape(1, 3);
  } else {
    throw Error(
        fmt::format("{}: \"camera-calibration\" \"R\" holds {} numbers, expected 9 or 3", what, s.R.total()));
  }
  s.T = matOf(c, "T", 3, 1, what);
  try {
    validateStereoCalib(s);
  } catch (const Error& e) {
    throw Error(fmt::format("{}: {}", what, e.what()));
  }
  return s;
}

nlohmann::json jsonOfMat(const cv::Mat& m) {
  cv::Mat d;
  m.convertTo(d, CV_64F);
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < d.rows; ++r) {
    nlohmann::json row = nlohmann::json::array();
    for (int c = 0; c < d.cols; ++c) row.push_back(d.at<double>(r, c));
    rows.push_back(row);
  }
  return rows;
}

struct Sequence {
  fs::path dir, video, frame_data, points;
  std::string name;
  StereoCalib calib;
  std::vector<int> frames;  // after the stride
};

class ScaredSequenceDataset final : public Dataset {
 public:
  ScaredSequenceDataset(const fs::path& root, const DatasetOptions& o) : root_(root), opt_(o) {
    if (opt_.frame_stride < 1) throw Error("scared-sequence: the frame stride must be at least 1");
    const std::vector<fs::path> dirs = findScaredSequences(root);
    if (dirs.empty()) {
      throw Error(fmt::format("{}: no SCARED keyframe sequence (a folder with data/rgb.mp4) in or below it",
                              root.string()));
    }
    for (const fs::path& d : dirs) {
      Sequence q;
      q.dir = d;
      q.video = d / "data" / "rgb.mp4";
      q.frame_data = d / "data" / "frame_data.tar.gz";
      q.points = d / "data" / "scene_points.tar.gz";
      requireFile(q.frame_data, "SCARED frame data (frame_data.tar.gz beside rgb.mp4)");
      requireFile(q.points, "SCARED point maps (scene_points.tar.gz beside rgb.mp4)");
      const auto rel = fs::relative(d, root).string();
      q.name = rel.empty() || rel == "." ? d.filename().string() : rel;
      ScaredFrameData fd = readScaredFrameData(q.frame_data);
      if (fd.frames.empty())
        throw Error(fmt::format("{}: the archive lists no frame", q.frame_data.string()));
      const fs::path yaml = d / "endoscope_calibration.yaml";
      if (isFile(yaml)) {
        q.calib = loadStereoCalib(yaml);
      } else if (!fd.calib.M1.empty()) {
        q.calib = fd.calib;
      } else {
        throw Error(
            fmt::format("{}: no calibration: neither endoscope_calibration.yaml nor a "
                        "\"camera-calibration\" in {}",
                        d.string(), q.frame_data.string()));
      }
      for (std::size_t k = 0; k < fd.frames.size(); k += opt_.frame_stride) q.frames.push_back(fd.frames[k]);
      // The video must hold every listed frame.
      StereoFrameSource probe(StereoSourceOptions{StereoLayout::TopBottom, q.video, {}, 0, 0, 1});
      if (probe.inputFrames() >= 0 && probe.inputFrames() <= fd.frames.back()) {
        throw Error(fmt::format("{}: the video has {} frames but {} lists frame {}", q.video.string(),
                                probe.inputFrames(), q.frame_data.string(), fd.frames.back()));
      }
      for (std::size_t k = 0; k < q.frames.size(); ++k) index_.emplace_back(sequences_.size(), k);
      sequences_.push_back(std::move(q));
    }
  }

  std::string kind() const override { return "scared-sequence"; }
  std::size_t size() const override { return index_.size(); }
  bool streaming() const override { return true; }
  std::string name(std::size_t i) const override {
    const auto [q, k] = index_.at(i);
    return fmt::format("{}/{:06d}", sequences_[q].name, sequences_[q].frames[k]);
  }

  Sample load(std::size_t i) const override {
    const auto [qi, k] = index_.at(i);
    const Sequence& q = sequences_[qi];
    const int frame = q.frames[k];
    const std::lock_guard<std::mutex> lock(mutex_);
    if (cursor_.seq != qi) {
      cursor_ = Cursor{};
      cursor_.seq = qi;
    }
    cv::Mat left, right;
    readVideoFrame(q, frame, left, right);
    if (!cursor_.rect) cursor_.rect = std::make_unique<Rectifier>(q.calib, left.size(), opt_.rectify);
    std::string member;
    const cv::Mat xyz = readPoints(q, frame, left.size(), member);
    const std::string what = fmt::format("{}: {}", q.points.string(), member);
    return rectifiedScaredSample(*cursor_.rect, left, right, xyz, name(i), what, opt_.require_gt, true);
  }

 private:
  struct Cursor {
    std::size_t seq = static_cast<std::size_t>(-1);
    std::unique_ptr<StereoFrameSource> video;
    int next_video = 0;  // the input frame video->next() gives next
    std::unique_ptr<ArchiveReader> points;
    bool scan_from_start = true;  // the point archive was opened for the current search
    std::unique_ptr<Rectifier> rect;
  };

  void readVideoFrame(const Sequence& q, int frame, cv::Mat& left, cv::Mat& right) const {
    if (!cursor_.video || frame < cursor_.next_video) {
      cursor_.video.reset();
      cursor_.video = std::make_unique<StereoFrameSource>(
          StereoSourceOptions{StereoLayout::TopBottom, q.video, {}, frame, 0, 1});
      cursor_.next_video = frame;
    }
    StereoFrame f;
    while (cursor_.next_video <= frame) {
      if (!cursor_.video->next(f)) {
        throw Error(fmt::format("{}: the video ends after frame {}, before frame {}", q.video.string(),
                                cursor_.next_video - 1, frame));
      }
      cursor_.next_video = f.index + 1;
    }
    left = f.left;
    right = f.right;
  }

  // The left view's point map of `frame`: members are looked for forwards from the last one read, then once
  // from the start (an archive whose members are not in frame order).
  cv::Mat readPoints(const Sequence& q, int frame, cv::Size view, std::string& member) const {
    for (int pass = 0; pass < 2; ++pass) {
      if (!cursor_.points) {
        cursor_.points = std::make_unique<ArchiveReader>(q.points, "SCARED point maps");
        cursor_.scan_from_start = true;
      }
      while (cursor_.points->next()) {
        if (scaredFrameNumber(cursor_.points->memberName()) != frame) continue;
        member = cursor_.points->memberName();
        cursor_.scan_from_start = false;  // the next search starts after this member
        const std::string name = fmt::format("{}: {}", q.points.string(), member);
        cv::Mat xyz = decodeFloatTiff(cursor_.points->read(), name);
        if (xyz.channels() != 3) {
          throw Error(fmt::format("{}: expected a 3-channel X,Y,Z point map, got {} channel(s)", name,
                                  xyz.channels()));
        }
        if (xyz.cols == view.width && xyz.rows == 2 * view.height) {
          xyz = xyz.rowRange(0, view.height).clone();  // the left view's rows; the right's follow
        } else if (xyz.size() != view) {
          throw Error(
              fmt::format("{}: the point map is {}x{}; the video's views are {}x{} (expected {}x{} "
                          "with the right view's rows below the left's, or {}x{})",
                          name, xyz.cols, xyz.rows, view.width, view.height, view.width, 2 * view.height,
                          view.width, view.height));
        }
        return xyz;
      }
      const bool searched_all = cursor_.scan_from_start;
      cursor_.points.reset();
      if (searched_all) break;
    }
    throw Error(fmt::format("{}: no point map for frame {} (scene_points{:06d}.tiff)", q.points.string(),
                            frame, frame));
  }

  fs::path root_;
  DatasetOptions opt_;
  std::vector<Sequence> sequences_;
  std::vector<std::pair<std::size_t, std::size_t>> index_;  // sample -> (sequence, frame within it)
  mutable std::mutex mutex_;
  mutable Cursor cursor_;
};

}  // namespace

std::vector<fs::path> findScaredSequences(const fs::path& root) {
  std::vector<fs::path> out;
  requireDir(root, "SCARED sequences");
  if (isFile(root / "data" / "rgb.mp4")) out.push_back(root);
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::recursive_directory_iterator();
       it.increment(ec)) {
    if (it->is_directory(ec) && it->path().filename() != "data" && isFile(it->path() / "data" / "rgb.mp4"))
      out.push_back(it->path());
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

int scaredFrameNumber(const std::string& member) {
  const std::string file = fs::path(member).filename().string();
  std::string digits;
  for (char c : file) {
    if (std::isdigit(static_cast<unsigned char>(c)) != 0) digits += c;
  }
  if (digits.empty() || digits.size() > 9) return -1;
  return std::stoi(digits);
}

ScaredFrameData readScaredFrameData(const fs::path& path) {
  ArchiveReader a(path, "SCARED frame data");
  std::vector<std::pair<int, cv::Matx44d>> frames;
  ScaredFrameData out;
  while (a.next()) {
    const std::string& member = a.memberName();
    if (fs::path(member).extension() != ".json") continue;
    const std::string what = fmt::format("{}: {}", path.string(), member);
    const int n = scaredFrameNumber(member);
    if (n < 0) throw Error(fmt::format("{}: no frame number in the member's name", what));
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(a.read());
    } catch (const nlohmann::json::exception& e) {
      throw Error(fmt::format("{}: not valid JSON: {}", what, e.what()));
    }
    if (!j.is_object()) throw Error(fmt::format("{}: expected a JSON object", what));
    cv::Matx44d pose = cv::Matx44d::eye();
    if (j.contains("camera-pose")) {
      std::vector<double> v;
      try {
        flatten(j.at("camera-pose"), v);
      } catch (const Error&) {
        v.clear();
      }
      if (v.size() != 16) throw Error(fmt::format("{}: \"camera-pose\" is not a 4x4 matrix", what));
      for (int r = 0; r < 16; ++r) pose.val[r] = v[static_cast<std::size_t>(r)];
    }
    if (out.calib.M1.empty() && j.contains("camera-calibration")) {
      if (!j.at("camera-calibration").is_object())
        throw Error(fmt::format("{}: \"camera-calibration\" is not an object", what));
      out.calib = calibOfJson(j.at("camera-calibration"), what);
    }
    frames.emplace_back(n, pose);
  }
  std::sort(frames.begin(), frames.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
  for (std::size_t k = 1; k < frames.size(); ++k) {
    if (frames[k].first == frames[k - 1].first)
      throw Error(fmt::format("{}: frame {} is listed twice", path.string(), frames[k].first));
  }
  for (const auto& [n, pose] : frames) {
    out.frames.push_back(n);
    out.poses.push_back(pose);
  }
  return out;
}

std::unique_ptr<Dataset> openScaredSequences(const fs::path& root, const DatasetOptions& options) {
  requireDir(root, "dataset");
  auto ds = std::make_unique<ScaredSequenceDataset>(root, options);
  return withGtOptions(std::move(ds), options);
}

std::unique_ptr<Dataset> openAnyDataset(const fs::path& root, const std::string& kind,
                                        const DatasetOptions& options) {
  if (kind == "scared-sequence") return openScaredSequences(root, options);
  if (kind == "auto" && options.hamlyn_split.empty()) {
    try {
      return openDataset(root, kind, options);
    } catch (const Error&) {
      std::error_code ec;
      if (!fs::is_directory(root, ec) || findScaredSequences(root).empty()) throw;
    }
    return openScaredSequences(root, options);
  }
  return openDataset(root, kind, options);
}

std::vector<std::string> anyDatasetKinds() {
  std::vector<std::string> k = datasetKinds();
  k.emplace_back("scared-sequence");
  return k;
}

void writeScaredSequence(const fs::path& dir, const StereoCalib& calib,
                         const std::vector<ScaredSequenceFrame>& frames, double fps) {
  if (frames.empty()) throw Error("writeScaredSequence: no frame");
  const cv::Size view = frames[0].left.size();
  makeDirs(dir / "data");
  writeStereoCalib(dir / "endoscope_calibration.yaml", calib);
  VideoFileWriter video(dir / "data" / "rgb.mp4", fps, {view.width, 2 * view.height});
  ArchiveWriter frame_data(dir / "data" / "frame_data.tar.gz");
  ArchiveWriter points(dir / "data" / "scene_points.tar.gz");
  nlohmann::json cal = {{"KL", jsonOfMat(calib.M1)}, {"DL", jsonOfMat(calib.D1)}, {"KR", jsonOfMat(calib.M2)},
                        {"DR", jsonOfMat(calib.D2)}, {"R", jsonOfMat(calib.R)},   {"T", jsonOfMat(calib.T)}};
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const ScaredSequenceFrame& f = frames[i];
    if (f.left.size() != view || f.right.size() != view || f.xyz.size() != view || f.xyz.type() != CV_32FC3) {
      throw Error(
          fmt::format("writeScaredSequence: frame {} does not match frame 0's {}x{} views and "
                      "CV_32FC3 points",
                      i, view.width, view.height));
    }
    cv::Mat stacked;
    cv::vconcat(f.left, f.right, stacked);
    video.write(stacked);
    nlohmann::json pose = nlohmann::json::array();
    for (int r = 0; r < 4; ++r) {
      nlohmann::json row = nlohmann::json::array();
      for (int c = 0; c < 4; ++c) row.push_back(f.pose(r, c));
      pose.push_back(row);
    }
    const nlohmann::json j = {
        {"camera-calibration", cal}, {"camera-pose", pose}, {"timestamp", static_cast<double>(i) / fps}};
    frame_data.add(fmt::format("frame_data/frame_data{:06d}.json", i), j.dump(4));
    cv::Mat both;
    cv::vconcat(f.xyz, cv::Mat::zeros(view, CV_32FC3), both);
    points.add(fmt::format("scene_points/scene_points{:06d}.tiff", i),
               encodeFloatTiff(both, fmt::format("scene_points{:06d}.tiff", i)));
  }
  video.close();
  frame_data.close();
  points.close();
}

}  // namespace endodepth::data

#include "data/datasets.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>
#include <utility>
#include <vector>

#include "data/image_io.h"
#include "data/io_depth.h"
#include "runtime/error.h"

namespace endodepth::data {

namespace {

const std::vector<std::string> kImageExts = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"};
const std::vector<std::string> kMapExts = {".exr", ".pfm", ".tif", ".tiff", ".png"};

bool isFile(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}
bool isDir(const fs::path& p) {
  std::error_code ec;
  return fs::is_directory(p, ec);
}

// The file in `dir` with stem `stem` and one of `exts`; empty when none.
fs::path findByStem(const fs::path& dir, const std::string& stem, const std::vector<std::string>& exts) {
  for (const auto& e : exts) {
    const fs::path p = dir / (stem + e);
    if (isFile(p)) return p;
  }
  return {};
}

void readPairInto(Sample& s, const fs::path& left, const fs::path& right) {
  s.left = readRgb8(left, "left image");
  s.right = readRgb8(right, "right image");
  requireSameSize(s.left, s.right, "left image " + left.string(), "right image " + right.string());
}

// ------------------------------------------------------------------------------------------------ SCARED
class ScaredDataset final : public Dataset {
 public:
  ScaredDataset(const fs::path& root, const DatasetOptions& o) : root_(root), opt_(o) {
    if (isFile(root / "Left_Image.png")) {
      dirs_.push_back(root);
    } else {
      for (auto it = fs::recursive_directory_iterator(root); it != fs::recursive_directory_iterator(); ++it) {
        if (it->is_regular_file() && it->path().filename() == "Left_Image.png")
          dirs_.push_back(it->path().parent_path());
      }
      std::sort(dirs_.begin(), dirs_.end());
    }
  }
  std::string kind() const override { return "scared"; }
  std::size_t size() const override { return dirs_.size(); }
  std::string name(std::size_t i) const override {
    const auto rel = fs::relative(dirs_.at(i), root_).string();
    return rel.empty() || rel == "." ? dirs_.at(i).filename().string() : rel;
  }
  Sample load(std::size_t i) const override {
    const fs::path& d = dirs_.at(i);
    ScaredFiles f;
    f.left = d / "Left_Image.png";
    f.right = d / "Right_Image.png";
    f.calib = d / "endoscope_calibration.yaml";
    if (isFile(d / "left_depth_map.tiff")) f.xyz_tiff = d / "left_depth_map.tiff";
    Sample s = loadScaredKeyframe(f, opt_.rectify, opt_.require_gt);
    s.name = name(i);
    return s;
  }

 private:
  fs::path root_;
  DatasetOptions opt_;
  std::vector<fs::path> dirs_;
};

// ------------------------------------------------------------------------------------------------ Hamlyn
class HamlynDataset final : public Dataset {
 public:
  HamlynDataset(const fs::path& root, const DatasetOptions& o) : opt_(o) {
    if (o.hamlyn_split.empty()) {
      const std::size_t seq = addSequence(root);
      for (const fs::path& lp : listFiles(seqs_[seq].dir / "image01", kImageExts))
        frames_.push_back({seq, lp});
    } else {
      readSplit(root, o.hamlyn_split);
    }
  }
  std::string kind() const override { return "hamlyn"; }
  std::size_t size() const override { return frames_.size(); }
  std::string name(std::size_t i) const override {
    const Frame& f = frames_.at(i);
    return seqs_[f.seq].dir.filename().string() + "/" + f.left.stem().string();
  }
  Sample load(std::size_t i) const override {
    Sample s;
    s.name = name(i);
    const Frame& f = frames_.at(i);
    const fs::path& seq = seqs_[f.seq].dir;
    const fs::path rp = findByStem(seq / "image02", f.left.stem().string(), kImageExts);
    if (rp.empty())
      throw Error(
          fmt::format("Hamlyn: no right image for {} in {}", f.left.string(), (seq / "image02").string()));
    readPairInto(s, f.left, rp);
    s.camera = seqs_[f.seq].camera;
    s.camera.width = s.left.cols;
    s.camera.height = s.left.rows;
    const fs::path dp = findByStem(seq / "depth01", f.left.stem().string(), {".png"});
    if (!dp.empty()) s.depth_mm = readPng16(dp, opt_.hamlyn_depth_scale);
    finishGt(s, dp.empty() ? f.left.string() : dp.string(), opt_.require_gt);
    return s;
  }

 private:
  struct Sequence {
    fs::path dir;  // the folder holding image01/, image02/, depth01/, intrinsics.txt
    Camera camera;
  };
  struct Frame {
    std::size_t seq;
    fs::path left;
  };

  // The sequence at `dir` (or the nested dir/<name>/ layout); returns its index, reading it once.
  std::size_t addSequence(const fs::path& dir) {
    fs::path seq = dir;
    if (!isDir(seq / "image01") && isDir(seq / dir.filename() / "image01")) seq = seq / dir.filename();
    for (std::size_t i = 0; i < seqs_.size(); ++i)
      if (seqs_[i].dir == seq) return i;
    requireDir(seq / "image01", "Hamlyn left images");
    requireDir(seq / "image02", "Hamlyn right images");
    seqs_.push_back({seq, loadHamlynIntrinsics(seq / "intrinsics.txt", opt_.hamlyn_baseline_mm)});
    return seqs_.size() - 1;
  }

  void readSplit(const fs::path& root, const fs::path& split) {
    std::istringstream in(readFile(split, "Hamlyn split file"));
    std::string line;
    std::set<std::pair<std::size_t, std::string>> seen;
    for (int no = 1; std::getline(in, line); ++no) {
      std::istringstream words(line);
      std::string folder, index, side, extra;
      if (!(words >> folder) || folder[0] == '#') continue;
      const auto bad = [&](const std::string& why) {
        return Error(
            fmt::format("{}:{}: {} (expected '<sequence folder> <frame index> [l|r]', e.g. 'rectified08 "
                        "1749 l')",
                        split.string(), no, why));
      };
      if (!(words >> index)) throw bad("no frame index");
      if (index.empty() || index.size() > 10 ||
          !std::all_of(index.begin(), index.end(), [](char c) { return c >= '0' && c <= '9'; }))
        throw bad(fmt::format("frame index '{}' is not a non-negative integer", index));
      if ((words >> side) && side != "l" && side != "r" && side != "L" && side != "R")
        throw bad(fmt::format("side '{}' is not l or r", side));
      if (words >> extra) throw bad(fmt::format("unexpected '{}'", extra));
      fs::path rel(folder);
      if (rel.filename() == "image01" || rel.filename() == "image02") rel = rel.parent_path();
      if (rel.is_absolute() || rel.empty())
        throw bad(fmt::format("'{}' is not a folder below the root", folder));
      std::size_t seq = 0;
      try {
        seq = addSequence(root / rel);
      } catch (const Error& e) {
        throw bad(e.what());
      }
      const std::string stem = fmt::format("{:010d}", std::stoll(index));
      if (!seen.insert({seq, stem}).second) continue;  // the other side of a frame already listed
      const fs::path lp = findByStem(seqs_[seq].dir / "image01", stem, kImageExts);
      if (lp.empty()) throw bad(fmt::format("no {}/image01/{}.png or .jpg", seqs_[seq].dir.string(), stem));
      frames_.push_back({seq, lp});
    }
    if (frames_.empty()) throw Error(fmt::format("{}: the Hamlyn split file names no frame", split.string()));
  }

  DatasetOptions opt_;
  std::vector<Sequence> seqs_;
  std::vector<Frame> frames_;
};

// ------------------------------------------------------------------------------------------------ SceneFlow
class SceneFlowDataset final : public Dataset {
 public:
  SceneFlowDataset(const fs::path& root, const DatasetOptions& o) : root_(root), opt_(o) {
    rgb_ = isDir(root / "RGB_cleanpass") ? root / "RGB_cleanpass" : root / "RGB_finalpass";
    requireDir(rgb_ / "left", "SceneFlow left images");
    requireDir(rgb_ / "right", "SceneFlow right images");
    frames_ = listFiles(rgb_ / "left", kImageExts);
    if (isFile(root / "calib.json")) {
      camera_ = readCalibJson(root / "calib.json").camera;
    } else {  // the standard FlyingThings3D / Monkaa virtual camera, baseline 1 scene unit
      camera_.fx = camera_.fy = 1050.0;
      camera_.cx = 479.5;
      camera_.cy = 269.5;
      camera_.baseline_mm = 1.0;
    }
  }
  std::string kind() const override { return "sceneflow"; }
  std::size_t size() const override { return frames_.size(); }
  std::string name(std::size_t i) const override { return frames_.at(i).stem().string(); }
  Sample load(std::size_t i) const override {
    Sample s;
    s.name = name(i);
    const fs::path& lp = frames_.at(i);
    const std::string stem = lp.stem().string();
    const fs::path rp = findByStem(rgb_ / "right", stem, kImageExts);
    if (rp.empty()) throw Error(fmt::format("SceneFlow: no right image for {}", lp.string()));
    readPairInto(s, lp, rp);
    s.camera = camera_;
    s.camera.width = s.left.cols;
    s.camera.height = s.left.rows;
    const fs::path dp = findByStem(root_ / "disparity" / "left", stem, {".pfm"});
    if (!dp.empty()) {
      s.disparity_px = readPfm(dp);
      if (s.disparity_px.channels() == 3) {  // some releases store 3 identical channels
        cv::extractChannel(s.disparity_px, s.disparity_px, 0);
      }
    }
    const fs::path op = findByStem(root_ / "occlusion" / "left", stem, {".png"});
    if (!op.empty()) {
      s.occlusion = readMask8(op, "SceneFlow occlusion");
      s.occlusion = s.occlusion > 0;  // 255 = occluded
    }
    finishGt(s, dp.empty() ? lp.string() : dp.string(), opt_.require_gt);
    return s;
  }

 private:
  fs::path root_, rgb_;
  DatasetOptions opt_;
  std::vector<fs::path> frames_;
  Camera camera_;
};

// ------------------------------------------------------------------------------------------------ Middlebury
class MiddleburyDataset final : public Dataset {
 public:
  MiddleburyDataset(const fs::path& root, const DatasetOptions& o) : root_(root), opt_(o) {
    if (isFile(root / "calib.txt")) {
      scenes_.push_back(root);
    } else {
      for (const auto& e : fs::directory_iterator(root)) {
        if (e.is_directory() && isFile(e.path() / "calib.txt")) scenes_.push_back(e.path());
      }
      std::sort(scenes_.begin(), scenes_.end());
    }
  }
  std::string kind() const override { return "middlebury"; }
  std::size_t size() const override { return scenes_.size(); }
  std::string name(std::size_t i) const override { return scenes_.at(i).filename().string(); }
  Sample load(std::size_t i) const override {
    const fs::path& d = scenes_.at(i);
    Sample s;
    s.name = name(i);
    readPairInto(s, d / "im0.png", d / "im1.png");
    s.camera = loadMiddleburyCalib(d / "calib.txt");
    if (s.camera.width > 0 && (s.camera.width != s.left.cols || s.camera.height != s.left.rows)) {
      throw Error(fmt::format("{}: calib.txt says {}x{} but im0.png is {}x{}", (d / "calib.txt").string(),
                              s.camera.width, s.camera.height, s.left.cols, s.left.rows));
    }
    s.camera.width = s.left.cols;
    s.camera.height = s.left.rows;
    const fs::path dp = d / "disp0GT.pfm";
    if (isFile(dp)) s.disparity_px = readPfm(dp);
    if (isFile(d / "mask0nocc.png")) {
      const cv::Mat m = readMask8(d / "mask0nocc.png", "Middlebury non-occlusion mask");
      s.occlusion = (m > 0) & (m < 255);  // 255 = non-occluded, 128 = occluded, 0 = unknown
    }
    finishGt(s, isFile(dp) ? dp.string() : d.string(), opt_.require_gt);
    return s;
  }

 private:
  fs::path root_;
  DatasetOptions opt_;
  std::vector<fs::path> scenes_;
};

// ------------------------------------------------------------------------------------------------ folder
class FolderDataset final : public Dataset {
 public:
  FolderDataset(const fs::path& root, const DatasetOptions& o) : root_(root), opt_(o) {
    requireDir(root / "left", "folder dataset left images");
    requireDir(root / "right", "folder dataset right images");
    frames_ = listFiles(root / "left", kImageExts);
    camera_ = readCalibJson(root / "calib.json").camera;
  }
  std::string kind() const override { return "folder"; }
  std::size_t size() const override { return frames_.size(); }
  std::string name(std::size_t i) const override { return frames_.at(i).stem().string(); }
  Sample load(std::size_t i) const override {
    Sample s;
    s.name = name(i);
    const fs::path& lp = frames_.at(i);
    const std::string stem = lp.stem().string();
    const fs::path rp = findByStem(root_ / "right", stem, kImageExts);
    if (rp.empty())
      throw Error(fmt::format("no right image for {} in {}", lp.string(), (root_ / "right").string()));
    readPairInto(s, lp, rp);
    s.camera = camera_;
    const fs::path pair_calib = root_ / "calib" / (stem + ".json");  // a per-pair rig overrides calib.json
    if (isFile(pair_calib)) s.camera = readCalibJson(pair_calib).camera;
    if (camera_.width > 0 && (camera_.width != s.left.cols || camera_.height != s.left.rows)) {
      throw Error(fmt::format("{}: calibration is for {}x{} but {} is {}x{}", (root_ / "calib.json").string(),
                              camera_.width, camera_.height, lp.string(), s.left.cols, s.left.rows));
    }
    s.camera.width = s.left.cols;
    s.camera.height = s.left.rows;
    fs::path gt = findByStem(root_ / "depth", stem, kMapExts);
    if (!gt.empty()) {
      s.depth_mm = readFloatMap(gt, opt_.png_depth_scale);
    } else {
      gt = findByStem(root_ / "disparity", stem, kMapExts);
      if (!gt.empty()) s.disparity_px = readFloatMap(gt, opt_.png_depth_scale);
    }
    auto optionalMask = [&](const char* dir, const char* what) {
      const fs::path p = findByStem(root_ / dir, stem, {".png"});
      return p.empty() ? cv::Mat() : readMask8(p, what);
    };
    auto optionalImage = [&](const char* dir, const char* what) {
      const fs::path p = findByStem(root_ / dir, stem, kImageExts);
      if (p.empty()) return cv::Mat();
      cv::Mat m = readRgb8(p, what);
      requireSameSize(s.left, m, "left image " + lp.string(), std::string(what) + " " + p.string());
      return m;
    };
    s.occlusion = optionalMask("occlusion", "occlusion mask");
    s.highlight_left = optionalMask("highlight_left", "left highlight mask");
    s.highlight_right = optionalMask("highlight_right", "right highlight mask");
    s.left_clean = optionalImage("left_clean", "clean left image");
    s.right_clean = optionalImage("right_clean", "clean right image");
    for (const cv::Mat* m : {&s.occlusion, &s.highlight_left, &s.highlight_right}) {
      if (!m->empty()) requireSameSize(s.left, *m, "left image " + lp.string(), "mask of " + stem);
    }
    finishGt(s, gt.empty() ? lp.string() : gt.string(), opt_.require_gt);
    return s;
  }

 private:
  fs::path root_;
  DatasetOptions opt_;
  std::vector<fs::path> frames_;
  Camera camera_;
};

std::string detectKind(const fs::path& root) {
  if (isDir(root / "left") && isDir(root / "right") && isFile(root / "calib.json")) return "folder";
  if (isDir(root / "RGB_cleanpass") || isDir(root / "RGB_finalpass")) return "sceneflow";
  if (isFile(root / "calib.txt") && isFile(root / "im0.png")) return "middlebury";
  if (isDir(root / "image01") || isDir(root / root.filename() / "image01")) return "hamlyn";
  if (isFile(root / "Left_Image.png")) return "scared";
  // A folder of datasets: look one level down.
  if (isDir(root)) {
    for (const auto& e : fs::directory_iterator(root)) {
      if (!e.is_directory()) continue;
      if (isFile(e.path() / "calib.txt") && isFile(e.path() / "im0.png")) return "middlebury";
      if (isFile(e.path() / "Left_Image.png") || isDir(e.path() / "keyframe_1")) return "scared";
    }
  }
  return "";
}

}  // namespace

std::vector<std::string> datasetKinds() {
  return {"auto", "scared", "hamlyn", "sceneflow", "middlebury", "folder"};
}

void finishGt(Sample& s, std::string_view what, bool require_gt) {
  const Camera& c = s.camera;
  c.validate(what);
  const bool has_depth = !s.depth_mm.empty(), has_disp = !s.disparity_px.empty();
  if (!has_depth && !has_disp) {
    if (require_gt) throw Error(fmt::format("{}: no ground truth found for sample '{}'", what, s.name));
    return;
  }
  cv::Mat& src = has_depth ? s.depth_mm : s.disparity_px;
  if (src.type() != CV_32FC1)
    throw Error(fmt::format("{}: ground truth must be a single-channel float map", what));
  requireSameSize(s.left, src, "left image", fmt::format("ground truth {}", what));
  cv::Mat other(src.size(), CV_32F);
  s.valid = cv::Mat(src.size(), CV_8U);
  std::size_t n = 0;
  for (int r = 0; r < src.rows; ++r) {
    float* a = src.ptr<float>(r);
    float* b = other.ptr<float>(r);
    auto* v = s.valid.ptr<std::uint8_t>(r);
    for (int x = 0; x < src.cols; ++x) {
      const double val = a[x];
      // Depth from disparity needs d + doffs > 0; a valid disparity is also > 0 (OP-loss convention).
      double conv = 0;
      bool ok = std::isfinite(val) && val > 0;
      if (ok) {
        conv = has_depth ? c.disparityFromDepth(val) : c.depthFromDisparity(val);
        ok = std::isfinite(conv) && conv > 0;
      }
      v[x] = ok ? 255 : 0;
      a[x] = ok ? static_cast<float>(val) : 0.0f;
      b[x] = ok ? static_cast<float>(conv) : 0.0f;
      n += ok;
    }
  }
  (has_depth ? s.disparity_px : s.depth_mm) = other;
  if (n == 0) {
    throw Error(fmt::format("{}: ground truth has no valid pixel (all zero, negative or non-finite)", what));
  }
}

Sample rectifiedScaredSample(const Rectifier& rect, const cv::Mat& left, const cv::Mat& right,
                             const cv::Mat& xyz, const std::string& name, std::string_view what,
                             bool require_gt, bool skip_without_gt) {
  Sample s;
  s.name = name;
  std::tie(s.left, s.right) = rect.rectify(left, right);
  s.camera = rect.calib().camera;
  if (!xyz.empty()) {
    cv::Mat disp;
    rect.projectPoints(xyz, s.depth_mm, disp);
    if (skip_without_gt && cv::countNonZero(s.depth_mm > 0) == 0) {
      // Every point is unknown or outside the rectified view: no GT, marked to be skipped, not an error.
      s.depth_mm.setTo(0.0f);
      s.disparity_px = cv::Mat::zeros(s.left.size(), CV_32F);
      s.valid = cv::Mat::zeros(s.left.size(), CV_8U);
      s.skip = "no GT pixel in the frame";
      return s;
    }
  }
  finishGt(s, what, require_gt);
  return s;
}

Sample loadScaredKeyframe(const ScaredFiles& f, const RectifyOptions& rectify, bool require_gt) {
  const cv::Mat left = readRgb8(f.left, "SCARED left image");
  const cv::Mat right = readRgb8(f.right, "SCARED right image");
  requireSameSize(left, right, "left image " + f.left.string(), "right image " + f.right.string());
  const StereoCalib calib = loadStereoCalib(f.calib);
  const Rectifier rect(calib, left.size(), rectify);
  std::string gt_what = f.left.string();
  cv::Mat xyz;
  if (!f.xyz_tiff.empty()) {
    xyz = readFloatTiff(f.xyz_tiff);
    gt_what = f.xyz_tiff.string();
    if (xyz.channels() != 3) {
      throw Error(fmt::format("{}: expected a 3-channel X,Y,Z point map, got {} channel(s)", gt_what,
                              xyz.channels()));
    }
    requireSameSize(left, xyz, "left image " + f.left.string(), "point map " + gt_what);
  } else if (!f.depth_png.empty()) {
    const cv::Mat depth = readPng16(f.depth_png, f.depth_png_scale);
    gt_what = f.depth_png.string();
    requireSameSize(left, depth, "left image " + f.left.string(), "depth map " + gt_what);
    xyz = rect.depthToPoints(depth);
  }
  return rectifiedScaredSample(rect, left, right, xyz, f.left.parent_path().filename().string(), gt_what,
                               require_gt);
}

// ---------------------------------------------------------------------------------------------- GT filter
GtFilter parseGtFilter(const std::string& name) {
  if (name == "none") return GtFilter::None;
  if (name == "bilateral") return GtFilter::Bilateral;
  throw Error(fmt::format("--gt-filter {}: unknown filter (none, bilateral)", name));
}

void BilateralGtFilter::validate() const {
  if (radius < 1 || radius > 32) throw Error(fmt::format("--gt-bf-radius {}: must be 1..32 px", radius));
  for (auto [v, flag] :
       {std::pair{sigma_space, "--gt-bf-sigma-space"}, std::pair{sigma_depth, "--gt-bf-sigma-depth"},
        std::pair{max_diff_mm, "--gt-bf-max-diff"}}) {
    if (!(v > 0) || !std::isfinite(v)) throw Error(fmt::format("{} {}: must be a positive number", flag, v));
  }
  if (!(min_weight >= 0) || !std::isfinite(min_weight))
    throw Error(fmt::format("--gt-bf-min-weight {}: must be a number >= 0", min_weight));
}

std::size_t filterGtBilateral(Sample& s, const BilateralGtFilter& f) {
  f.validate();
  if (s.depth_mm.empty() || s.valid.empty()) return 0;
  const int r = f.radius, side = 2 * r + 1, rows = s.depth_mm.rows, cols = s.depth_mm.cols;
  std::vector<double> spatial(static_cast<std::size_t>(side * side));
  for (int dy = -r; dy <= r; ++dy) {
    for (int dx = -r; dx <= r; ++dx) {
      spatial[static_cast<std::size_t>((dy + r) * side + dx + r)] =
          std::exp(-(dx * dx + dy * dy) / (2.0 * f.sigma_space * f.sigma_space));
    }
  }
  const double inv_2sd2 = 1.0 / (2.0 * f.sigma_depth * f.sigma_depth);
  cv::Mat remove(s.depth_mm.size(), CV_8U, cv::Scalar(0));
  std::size_t removed = 0;
  for (int y = 0; y < rows; ++y) {
    for (int x = 0; x < cols; ++x) {
      if (s.valid.at<std::uint8_t>(y, x) == 0) continue;
      const double z = s.depth_mm.at<float>(y, x);
      double sw = 0, swz = 0;
      for (int dy = -r; dy <= r; ++dy) {
        const int yy = y + dy;
        if (yy < 0 || yy >= rows) continue;
        const float* zr = s.depth_mm.ptr<float>(yy);
        const std::uint8_t* vr = s.valid.ptr<std::uint8_t>(yy);
        for (int dx = -r; dx <= r; ++dx) {
          const int xx = x + dx;
          if (xx < 0 || xx >= cols || vr[xx] == 0 || (dx == 0 && dy == 0)) continue;
          const double d = zr[xx] - z;
          const double w =
              spatial[static_cast<std::size_t>((dy + r) * side + dx + r)] * std::exp(-d * d * inv_2sd2);
          sw += w;
          swz += w * zr[xx];
        }
      }
      if (sw < f.min_weight || !(sw > 0) || std::abs(z - swz / sw) > f.max_diff_mm) {
        remove.at<std::uint8_t>(y, x) = 255;
        ++removed;
      }
    }
  }
  s.depth_mm.setTo(0.0f, remove);
  if (!s.disparity_px.empty()) s.disparity_px.setTo(0.0f, remove);
  s.valid.setTo(0, remove);
  return removed;
}

namespace {
// DatasetOptions' GT filter and minimum GT coverage around any dataset.
class GtOptionsDataset final : public Dataset {
 public:
  GtOptionsDataset(std::unique_ptr<Dataset> inner, const DatasetOptions& o)
      : inner_(std::move(inner)), opt_(o) {}
  std::string kind() const override { return inner_->kind(); }
  std::size_t size() const override { return inner_->size(); }
  std::string name(std::size_t i) const override { return inner_->name(i); }
  bool streaming() const override { return inner_->streaming(); }
  Sample load(std::size_t i) const override {
    Sample s = inner_->load(i);
    if (!s.hasGt() || !s.skip.empty()) return s;
    if (opt_.gt_filter == GtFilter::Bilateral) filterGtBilateral(s, opt_.bilateral);
    const double share =
        static_cast<double>(cv::countNonZero(s.valid)) / static_cast<double>(s.valid.total());
    if (share < opt_.min_gt_fraction) {
      s.skip = fmt::format("GT covers {:.2f} % of the frame{} (under --min-gt {:.2f} %)", 100.0 * share,
                           opt_.gt_filter == GtFilter::None ? "" : " after the GT filter",
                           100.0 * opt_.min_gt_fraction);
    } else if (opt_.require_gt && share == 0) {
      throw Error(fmt::format("sample '{}': the GT filter removed every GT pixel", s.name));
    }
    return s;
  }

 private:
  std::unique_ptr<Dataset> inner_;
  DatasetOptions opt_;
};
}  // namespace

std::unique_ptr<Dataset> withGtOptions(std::unique_ptr<Dataset> ds, const DatasetOptions& o) {
  if (o.gt_filter == GtFilter::Bilateral) o.bilateral.validate();
  if (!(o.min_gt_fraction >= 0 && o.min_gt_fraction <= 1))
    throw Error(fmt::format("--min-gt {}: must be a fraction in [0, 1]", o.min_gt_fraction));
  if (o.gt_filter == GtFilter::None && o.min_gt_fraction == 0) return ds;
  return std::make_unique<GtOptionsDataset>(std::move(ds), o);
}

std::unique_ptr<Dataset> openDataset(const fs::path& root, const std::string& kind_in,
                                     const DatasetOptions& o) {
  requireDir(root, "dataset");
  const std::string kind =
      kind_in == "auto" ? (o.hamlyn_split.empty() ? detectKind(root) : "hamlyn") : kind_in;
  if (!o.hamlyn_split.empty() && kind != "hamlyn")
    throw Error(fmt::format("--split {}: split files are for --dataset hamlyn, not {}",
                            o.hamlyn_split.string(), kind));
  std::unique_ptr<Dataset> ds;
  if (kind == "scared") {
    ds = std::make_unique<ScaredDataset>(root, o);
  } else if (kind == "hamlyn") {
    ds = std::make_unique<HamlynDataset>(root, o);
  } else if (kind == "sceneflow") {
    ds = std::make_unique<SceneFlowDataset>(root, o);
  } else if (kind == "middlebury") {
    ds = std::make_unique<MiddleburyDataset>(root, o);
  } else if (kind == "folder") {
    ds = std::make_unique<FolderDataset>(root, o);
  } else if (kind.empty()) {
    throw Error(
        fmt::format("{}: not a known dataset layout (scared, hamlyn, sceneflow, middlebury, folder); see "
                    "docs/data.md",
                    root.string()));
  } else {
    throw Error(
        fmt::format("unknown dataset kind '{}' (expected auto, scared, hamlyn, sceneflow, middlebury or "
                    "folder)",
                    kind));
  }
  if (ds->size() == 0) throw Error(fmt::format("{}: the {} dataset holds no sample", root.string(), kind));
  return withGtOptions(std::move(ds), o);
}

}  // namespace endodepth::data

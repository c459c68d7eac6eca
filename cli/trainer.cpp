#include "cli/trainer.h"

#include <fmt/core.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <numbers>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <sstream>

#include "cli/run_log.h"
#include "data/plot.h"
#include "nets/checkpoint.h"
#include "nets/sttr.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/ops.h"
#include "runtime/optim.h"

namespace fs = std::filesystem;

namespace endodepth::cli {

// --- RNG ---------------------------------------------------------------------------------------------------------

TrainRng::TrainRng(std::uint64_t seed) : gen_(seed) {}

std::uint64_t TrainRng::next() {
  return gen_();
}

double TrainRng::uniform() {
  return static_cast<double>(gen_() >> 11) * 0x1.0p-53;
}

double TrainRng::uniform(double lo, double hi) {
  return lo + (hi - lo) * uniform();
}

std::int64_t TrainRng::uniformInt(std::int64_t lo, std::int64_t hi) {
  if (hi <= lo) return lo;
  const std::uint64_t range = static_cast<std::uint64_t>(hi - lo) + 1;
  if (range == 0) return static_cast<std::int64_t>(gen_());  // the whole 64-bit range
  const std::uint64_t limit =
      std::numeric_limits<std::uint64_t>::max() - std::numeric_limits<std::uint64_t>::max() % range;
  std::uint64_t v = 0;
  do {
    v = gen_();
  } while (v >= limit);  // rejection: no modulo bias
  return lo + static_cast<std::int64_t>(v % range);
}

std::string TrainRng::state() const {
  std::ostringstream s;
  s << gen_;
  return s.str();
}

void TrainRng::setState(const std::string& state) {
  std::istringstream s(state);
  std::mt19937_64 g;
  s >> g;
  if (s.fail()) throw Error("the checkpoint's RNG state (train.rng) is malformed");
  gen_ = g;
}

// --- flags -------------------------------------------------------------------------------------------------------

std::pair<int, int> parseHxW(const std::string& text, const std::string& flag) {
  int h = 0, w = 0;
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &h, &x, &w, &extra) != 3 || (x != 'x' && x != 'X') || h < 0 ||
      w < 0) {
    throw Error(fmt::format("{} must look like HxW (e.g. 256x512), got '{}'", flag, text));
  }
  return {h, w};
}

void TrainConfig::validate() const {
  if (model != "sttr-light")
    throw Error(fmt::format("--model {}: unknown model (available: sttr-light)", model));
  const auto kinds = data::datasetKinds();
  if (dataset != "synthetic" && std::find(kinds.begin(), kinds.end(), dataset) == kinds.end()) {
    throw Error(
        fmt::format("--dataset {}: unknown kind (choose synthetic, scared, hamlyn, sceneflow, middlebury, "
                    "folder or auto)",
                    dataset));
  }
  if (data.empty()) throw Error("--data: no training dataset given");
  if (!fs::is_directory(data)) throw Error(fmt::format("--data {}: no such folder", data.string()));
  if (!val_data.empty() && !fs::is_directory(val_data)) {
    throw Error(fmt::format("--val {}: no such folder", val_data.string()));
  }
  if (out.empty() && resume.empty()) throw Error("--out: no run folder given");
  if (!init.empty() && !resume.empty()) {
    throw Error("--init and --resume exclude each other (a resumed run continues from its checkpoint)");
  }
  if (!init.empty() && !fs::is_regular_file(init)) {
    throw Error(fmt::format("--init {}: no such file", init.string()));
  }
  if (!resume.empty() && !fs::exists(resume)) {
    throw Error(fmt::format("--resume {}: no such run folder or checkpoint", resume.string()));
  }
  if ((steps > 0) == (epochs > 0)) throw Error("give exactly one of --steps N or --epochs N (N > 0)");
  if (steps < 0 || epochs < 0) throw Error("--steps / --epochs must be positive");
  if (batch < 1) throw Error(fmt::format("--batch {}: must be >= 1", batch));
  auto sideOk = [](int v) { return v == 0 || v >= nets::kSttrMinSize; };
  if (!sideOk(crop_h) || !sideOk(crop_w)) {
    throw Error(fmt::format("--crop {}x{}: STTR-light needs crops of at least {}x{} (0 = the whole image)",
                            crop_h, crop_w, nets::kSttrMinSize, nets::kSttrMinSize));
  }
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(lr)) throw Error(fmt::format("--lr {}: must be finite and > 0", lr));
  if (!std::isfinite(weight_decay) || weight_decay < 0) {
    throw Error(fmt::format("--weight-decay {}: must be finite and >= 0", weight_decay));
  }
  if (!positive(clip)) throw Error(fmt::format("--clip {}: must be finite and > 0", clip));
  if (!positive(lr_decay) || lr_decay > 1) {
    throw Error(fmt::format("--lr-decay {}: must be in (0, 1] (1 = no decay)", lr_decay));
  }
  if (!std::isfinite(loss.op_weight) || loss.op_weight < 0) {
    throw Error(fmt::format("--op-weight {}: must be finite and >= 0", loss.op_weight));
  }
  for (const auto& [name, v] : {std::pair{"--alpha1", loss.op.alpha1}, std::pair{"--alpha2", loss.op.alpha2},
                                std::pair{"--beta", loss.op.beta}}) {
    if (!std::isfinite(v) || v < 0) throw Error(fmt::format("{} {}: must be finite and >= 0", name, v));
  }
  if (!(val_split >= 0 && val_split <= 0.9)) {
    throw Error(fmt::format("--val-split {}: must be in [0, 0.9]", val_split));
  }
  if (val_every < 0) throw Error(fmt::format("--val-every {}: must be >= 0", val_every));
  if (val_every > 0 && val_data.empty() && val_split <= 0) {
    throw Error("--val-every needs a validation set: --val DIR and/or --val-split F");
  }
  if (val_max_samples < 0) throw Error("--val-max: must be >= 0");
  if (log_every < 1) throw Error(fmt::format("--log-every {}: must be >= 1", log_every));
  if (checkpoint_every < 1) throw Error(fmt::format("--checkpoint-every {}: must be >= 1", checkpoint_every));
  if (keep_last < 1) throw Error(fmt::format("--keep {}: must be >= 1", keep_last));
  parseDespecularMethod(despecular.method);
  if (despecular.method == "net" && despecular.weights.empty()) {
    throw Error("--despecular net needs --despecular-weights FILE (written by `endodepth despecular-train`)");
  }
}

// --- augmentation ------------------------------------------------------------------------------------------------
namespace {

std::uint8_t clip8(double v) {
  // albumentations clips to [0, 255] and casts to uint8 (truncation)
  return static_cast<std::uint8_t>(std::clamp(v, 0.0, 255.0));
}

void shiftRgb(cv::Mat& img, const double shift[3]) {
  std::uint8_t lut[3][256];
  for (int c = 0; c < 3; ++c)
    for (int v = 0; v < 256; ++v) lut[c][v] = clip8(v + shift[c]);
  for (int y = 0; y < img.rows; ++y) {
    auto* p = img.ptr<std::uint8_t>(y);
    for (int x = 0; x < img.cols; ++x)
      for (int c = 0; c < 3; ++c) p[3 * x + c] = lut[c][p[3 * x + c]];
  }
}

void brightnessContrast(cv::Mat& img, double alpha, double beta) {
  std::uint8_t lut[256];
  for (int v = 0; v < 256; ++v) lut[v] = clip8(v * alpha + beta * 255.0);  // brightness_by_max
  for (int y = 0; y < img.rows; ++y) {
    auto* p = img.ptr<std::uint8_t>(y);
    for (int x = 0; x < img.cols * 3; ++x) p[x] = lut[p[x]];
  }
}

void gaussNoise(cv::Mat& img, double sigma, TrainRng& rng) {
  // Box-Muller, both values used, in a fixed order
  for (int y = 0; y < img.rows; ++y) {
    auto* p = img.ptr<std::uint8_t>(y);
    for (int x = 0; x < img.cols * 3; x += 2) {
      const double u1 = 1.0 - rng.uniform(), u2 = rng.uniform();
      const double r = std::sqrt(-2.0 * std::log(u1)) * sigma;
      p[x] = clip8(p[x] + r * std::cos(2 * std::numbers::pi * u2));
      if (x + 1 < img.cols * 3) p[x + 1] = clip8(p[x + 1] + r * std::sin(2 * std::numbers::pi * u2));
    }
  }
}

}  // namespace

bool augmentTrainSample(const data::Sample& in, int crop_h, int crop_w, bool augment, TrainRng& rng,
                        data::Sample& out) {
  const int H = in.left.rows, W = in.left.cols;
  const int ch = crop_h > 0 ? std::min(crop_h, H) : H;
  const int cw = crop_w > 0 ? std::min(crop_w, W) : W;
  // dataset/stereo_albumentation.py get_random_crop_coords: y first, then x
  const int y1 = static_cast<int>(rng.uniformInt(0, H - ch));
  const int x1 = static_cast<int>(rng.uniformInt(0, W - cw));
  const cv::Rect roi(x1, y1, cw, ch);
  out = data::Sample{};
  out.name = in.name;
  out.left = in.left(roi).clone();
  out.right = in.right(roi).clone();
  out.camera = in.camera;
  out.camera.cx -= x1;
  out.camera.cy -= y1;
  out.camera.width = cw;
  out.camera.height = ch;
  if (!in.hasGt()) return false;
  cv::Mat disp = in.disparity_px(roi).clone(), depth = in.depth_mm(roi).clone();
  cv::Mat occ = in.occlusion.empty() ? cv::Mat(ch, cw, CV_8UC1, cv::Scalar(0)) : in.occlusion(roi).clone();

  if (augment) {
    // RandomShiftRotate (right view only): vertical shift U(-1.5, 1.5) px and rotation U(-0.2, 0.2) degrees
    // about the origin; the official call passes INTER_CUBIC in the `dst` slot, so it interpolates linearly.
    const double shift = rng.uniform(-1.5, 1.5);
    const double rot = rng.uniform(-0.2, 0.2) * std::numbers::pi / 180.0;
    const cv::Matx23d m(std::cos(rot), -std::sin(rot), 0.0, std::sin(rot), std::cos(rot), shift);
    cv::Mat warped;
    cv::warpAffine(out.right, warped, m, out.right.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    out.right = warped;
    // RGBShiftStereo: per-channel shift U(-20, 20), drawn again for the right view with probability 0.3
    double sl[3], sr[3];
    for (double& s : sl) s = rng.uniform(-20, 20);
    if (rng.uniform() < 0.3) {
      for (double& s : sr) s = rng.uniform(-20, 20);
    } else {
      std::copy(sl, sl + 3, sr);
    }
    shiftRgb(out.left, sl);
    shiftRgb(out.right, sr);
    // OneOf(GaussNoiseStereo (variance U(10, 50), right always independent), RandomBrightnessContrastStereo
    // (alpha 1 + U(-0.1, 0.1), beta U(-0.1, 0.1) x 255, drawn again for the right view with probability 0.5))
    if (rng.uniform() < 0.5) {
      const double sigma_l = std::sqrt(rng.uniform(10, 50));
      gaussNoise(out.left, sigma_l, rng);
      const double sigma_r = std::sqrt(rng.uniform(10, 50));
      gaussNoise(out.right, sigma_r, rng);
    } else {
      const double al = 1 + rng.uniform(-0.1, 0.1), bl = rng.uniform(-0.1, 0.1);
      double ar = al, br = bl;
      if (rng.uniform() < 0.5) {
        ar = 1 + rng.uniform(-0.1, 0.1);
        br = rng.uniform(-0.1, 0.1);
      }
      brightnessContrast(out.left, al, bl);
      brightnessContrast(out.right, ar, br);
    }
  }

  // dataset/preprocess.py augment(): disparities outside [0, w] are dropped, left pixels whose match falls left
  // of the image (x - d < 0) are occluded, occluded pixels carry no disparity. Depth keeps the same validity.
  out.valid = cv::Mat(ch, cw, CV_8UC1, cv::Scalar(0));
  int n_valid = 0;
  for (int y = 0; y < ch; ++y) {
    float* d = disp.ptr<float>(y);
    float* z = depth.ptr<float>(y);
    auto* o = occ.ptr<std::uint8_t>(y);
    auto* v = out.valid.ptr<std::uint8_t>(y);
    for (int x = 0; x < cw; ++x) {
      if (!(d[x] <= static_cast<float>(cw)) || d[x] < 0) d[x] = 0;
      if (static_cast<float>(x) - d[x] < 0) o[x] = 255;
      if (o[x] != 0 || d[x] <= 0 || !(z[x] > 0)) {
        d[x] = 0;
        z[x] = 0;
      } else {
        v[x] = 255;
        ++n_valid;
      }
    }
  }
  out.disparity_px = disp;
  out.depth_mm = depth;
  out.occlusion = occ;
  return n_valid > 0;
}

// --- the trainer -------------------------------------------------------------------------------------------------
namespace {

const std::vector<std::string> kColumns = {"step",   "epoch",   "lr",      "loss",     "rr",      "l1_raw",
                                           "l1",     "occ_be",  "op",      "p2p",      "n2n",     "grad_norm",
                                           "step_s", "skipped", "val_mae", "val_rmse", "val_epe", "val_bad3"};

// Samples of a dataset by index, despecularised once and cached.
class SampleSource {
 public:
  SampleSource(std::unique_ptr<data::Dataset> ds, const Despecularizer* stage, int cache)
      : ds_(std::move(ds)), stage_(stage), cache_(cache) {}
  const data::Dataset& dataset() const { return *ds_; }
  data::Sample load(std::size_t i) {
    if (auto it = cached_.find(i); it != cached_.end()) return it->second;
    data::Sample s = ds_->load(i);
    if (stage_ != nullptr && stage_->enabled()) {
      s.left = stage_->apply(s.left);
      s.right = stage_->apply(s.right);
    }
    if (static_cast<int>(cached_.size()) < cache_) cached_.emplace(i, s);
    return s;
  }

 private:
  std::unique_ptr<data::Dataset> ds_;
  const Despecularizer* stage_;
  int cache_;
  std::map<std::size_t, data::Sample> cached_;
};

std::string joinIndices(const std::vector<std::size_t>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? "," : "") + std::to_string(v[i]);
  return s;
}

std::vector<std::size_t> splitIndices(const std::string& s, const std::string& what) {
  std::vector<std::size_t> v;
  std::stringstream ss(s);
  std::string t;
  try {
    while (std::getline(ss, t, ',')) {
      if (!t.empty()) v.push_back(static_cast<std::size_t>(std::stoull(t)));
    }
  } catch (const std::exception&) {
    throw Error(fmt::format("{}: malformed sample order in the checkpoint", what));
  }
  return v;
}

double finiteOr(const Tensor& t, double fallback) {
  return t.defined() ? t.item() : fallback;
}

std::string describeConfig(const TrainConfig& c) {
  nlohmann::json j;
  auto g = [](double v) { return fmt::format("{:g}", v); };  // floats as text: exact comparison, short
  j["dataset"] = c.dataset;
  j["data"] = c.data.string();
  j["val"] = c.val_data.string();
  j["val_split"] = g(c.val_split);
  j["crop"] = fmt::format("{}x{}", c.crop_h, c.crop_w);
  j["batch"] = c.batch;
  j["augment"] = c.augment;
  j["lr"] = g(c.lr);
  j["weight_decay"] = g(c.weight_decay);
  j["clip"] = g(c.clip);
  j["lr_decay"] = g(c.lr_decay);
  j["loss"] = c.loss.sttrWeightsString();
  j["op_weight"] = g(c.loss.op_weight);
  j["alpha1"] = g(c.loss.op.alpha1);
  j["alpha2"] = g(c.loss.op.alpha2);
  j["beta"] = g(c.loss.op.beta);
  j["despecular"] = c.despecular.method;
  j["seed"] = c.seed;
  return j.dump();
}

std::string valString(const ValResult& v) {
  return fmt::format("{:.17g},{:.17g},{:.17g},{:.17g},{}", v.mae_mm, v.rmse_mm, v.epe_px, v.bad3, v.frames);
}

ValResult parseVal(const std::string& s) {
  ValResult v;
  double f = 0;
  if (std::sscanf(s.c_str(), "%lf,%lf,%lf,%lf,%lf", &v.mae_mm, &v.rmse_mm, &v.epe_px, &v.bad3, &f) == 5) {
    v.frames = static_cast<std::size_t>(f);
  }
  return v;
}

void removeStaleTemporaries(const fs::path& dir) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    // writeSafetensors: "<file>.tmp.<pid>"; data::writeAtomic: ".<stem>.tmp-<pid>-<n><ext>"
    if (n.find(".safetensors.tmp.") != std::string::npos ||
        (n.rfind('.', 0) == 0 && n.find(".tmp-") != std::string::npos)) {
      std::error_code rm;
      fs::remove(e.path(), rm);
    }
  }
}

void writeCurves(const fs::path& log, const fs::path& png) {
  const auto [header, rows] = CsvLog::read(log);
  auto col = [&](const std::string& name) {
    const auto it = std::find(header.begin(), header.end(), name);
    return it == header.end() ? -1 : static_cast<int>(it - header.begin());
  };
  auto series = [&](const std::string& name) {
    data::Series s;
    s.name = name;
    const int c = col(name);
    if (c < 0) return s;
    for (const auto& r : rows) {
      if (static_cast<int>(r.size()) > c && std::isfinite(r[static_cast<std::size_t>(c)])) {
        s.x.push_back(r[0]);
        s.y.push_back(r[static_cast<std::size_t>(c)]);
      }
    }
    return s;
  };
  data::Panel losses{"training losses", "loss", true, {}};
  for (const char* n : {"loss", "rr", "l1_raw", "l1", "occ_be", "op"}) {
    data::Series s = series(n);
    if (!s.x.empty()) losses.series.push_back(std::move(s));
  }
  data::Panel depth{"validation depth error", "mm", false, {}};
  for (const char* n : {"val_mae", "val_rmse"}) {
    data::Series s = series(n);
    if (!s.x.empty()) depth.series.push_back(std::move(s));
  }
  data::Panel epe{"validation disparity EPE", "px", false, {}};
  if (data::Series s = series("val_epe"); !s.x.empty()) epe.series.push_back(std::move(s));
  data::writeCurvesPng(png, {losses, depth, epe});
}

struct Runner {
  const TrainConfig& cfg;
  void say(const std::string& text) const {
    if (cfg.quiet) return;
    std::fputs(text.c_str(), stdout);
    std::fflush(stdout);
  }
};

// Accumulates the pixel-weighted metrics of the frames with GT.
std::size_t validateInto(const nets::SttrLight& model, SampleSource& src,
                         const std::vector<std::size_t>& indices, float max_depth, DepthMetrics& dm,
                         DisparityMetrics& pm) {
  std::size_t frames = 0;
  for (std::size_t i : indices) {
    const data::Sample s = src.load(i);
    if (!s.hasGt()) continue;
    const SttrPrediction p = predictSttr(model, s.left, s.right, s.camera);
    const FrameMetrics f = frameMetrics(p.disparity, p.depth, p.occlusion, s, max_depth);
    dm.merge(f.depth);
    pm.merge(f.disp);
    ++frames;
  }
  return frames;
}

}  // namespace

TrainResult runTraining(const TrainConfig& config) {
  config.validate();
  TrainConfig cfg = config;
  if (cfg.dataset == "synthetic") cfg.dataset = "folder";
  const Runner r{cfg};

  // --- run folder and checkpoint to resume from
  std::optional<fs::path> resume_ckpt;
  if (!cfg.resume.empty()) {
    if (fs::is_directory(cfg.resume)) {
      resume_ckpt = nets::CheckpointKeeper(cfg.resume, 1).latest();
      if (!resume_ckpt) {
        throw Error(fmt::format("--resume {}: no checkpoint (ckpt_<step>.safetensors) in this folder",
                                cfg.resume.string()));
      }
    } else {
      resume_ckpt = cfg.resume;
    }
    if (cfg.out.empty())
      cfg.out = resume_ckpt->parent_path().empty() ? fs::path(".") : resume_ckpt->parent_path();
  }
  std::error_code ec;
  fs::create_directories(cfg.out, ec);
  if (ec)
    throw Error(fmt::format("--out {}: cannot create the run folder: {}", cfg.out.string(), ec.message()));
  nets::CheckpointKeeper keeper(cfg.out, cfg.keep_last);
  if (!resume_ckpt && keeper.latest()) {
    throw Error(
        fmt::format("--out {}: the folder already holds checkpoints of a run; continue it with --resume {} "
                    "or choose another --out",
                    cfg.out.string(), cfg.out.string()));
  }
  removeStaleTemporaries(cfg.out);

  // --- data
  const Despecularizer stage(cfg.despecular);
  SampleSource train_src(data::openDataset(cfg.data, cfg.dataset, cfg.dataset_options), &stage,
                         cfg.cache_samples);
  const std::size_t n_all = train_src.dataset().size();
  std::size_t n_heldout = 0;
  if (cfg.val_split > 0) {
    n_heldout = static_cast<std::size_t>(std::ceil(cfg.val_split * static_cast<double>(n_all)));
    if (n_heldout >= n_all) {
      throw Error(fmt::format("--val-split {}: holds out all {} samples of --data {}", cfg.val_split, n_all,
                              cfg.data.string()));
    }
  }
  const std::size_t n_train = n_all - n_heldout;
  std::unique_ptr<SampleSource> val_ext;
  if (!cfg.val_data.empty()) {
    val_ext = std::make_unique<SampleSource>(
        data::openDataset(cfg.val_data, cfg.dataset, cfg.dataset_options), &stage, cfg.cache_samples);
  }
  // Validation frames: the held-out tail of --data, then --val.
  std::vector<std::size_t> val_split_idx, val_ext_idx;
  for (std::size_t i = n_train; i < n_all; ++i) val_split_idx.push_back(i);
  if (val_ext) {
    for (std::size_t i = 0; i < val_ext->dataset().size(); ++i) val_ext_idx.push_back(i);
  }
  if (cfg.val_max_samples > 0) {
    const auto cap = static_cast<std::size_t>(cfg.val_max_samples);
    if (val_split_idx.size() > cap) val_split_idx.resize(cap);
    if (val_split_idx.size() + val_ext_idx.size() > cap) val_ext_idx.resize(cap - val_split_idx.size());
  }
  const bool has_val = !val_split_idx.empty() || !val_ext_idx.empty();
  float max_depth = cfg.max_depth;
  if (max_depth < 0) {
    const std::string kind = train_src.dataset().kind();
    max_depth = kind == "scared" ? 150.0f : kind == "hamlyn" ? 300.0f : 0.0f;
  }

  // --- model, optimizer, state
  nets::Initializer init0(0);
  nets::SttrLight model(init0);
  if (!cfg.init.empty()) {
    nets::loadSttrWeights(model, cfg.init);
  } else {
    nets::initSttrWeights(model, cfg.seed);
  }
  model.train();
  const AdamWOptions adam{cfg.lr, 0.9f, 0.999f, 1e-8f, cfg.weight_decay};
  AdamW opt(model.parameters(), adam);
  TrainRng rng(cfg.seed);
  nets::TrainState st;
  std::vector<std::size_t> order;
  std::size_t pos = 0;
  std::int64_t skipped = 0, best_step = -1;
  ValResult best_val;
  if (resume_ckpt) {
    st = nets::loadCheckpoint(*resume_ckpt, model, opt);
    const std::string where = resume_ckpt->string();
    if (st.rng.empty()) throw Error(fmt::format("{}: the checkpoint has no RNG state (train.rng)", where));
    rng.setState(st.rng);
    order = splitIndices(st.extra.count("order") ? st.extra.at("order") : "", where);
    for (std::size_t i : order) {
      if (i >= n_train) {
        throw Error(
            fmt::format("{}: its sample order refers to sample {} but --data {} has {} training samples "
                        "(resume with the same data and --val-split)",
                        where, i, cfg.data.string(), n_train));
      }
    }
    try {
      pos = st.extra.count("pos") ? std::stoull(st.extra.at("pos")) : 0;
      skipped = st.extra.count("skipped") ? std::stoll(st.extra.at("skipped")) : 0;
      best_step = st.extra.count("best_step") ? std::stoll(st.extra.at("best_step")) : -1;
    } catch (const std::exception&) {
      throw Error(fmt::format("{}: malformed trainer state (extra.pos / skipped / best_step)", where));
    }
    if (st.extra.count("best_val")) best_val = parseVal(st.extra.at("best_val"));
    if (const auto it = st.extra.find("config"); it != st.extra.end()) {
      const auto before = nlohmann::json::parse(it->second, nullptr, false);
      const auto now = nlohmann::json::parse(describeConfig(cfg));
      if (before.is_object()) {
        for (const auto& [k, v] : now.items()) {
          if (before.contains(k) && before[k] != v) {
            r.say(fmt::format(
                "warning: --resume: {} was {} in the checkpoint and is {} now (the run will differ from an "
                "uninterrupted one)\n",
                k, before[k].dump(), v.dump()));
          }
        }
      }
    }
    opt.setOptions(adam);  // the command line's settings (the checkpoint's unless changed on purpose)
  }
  const std::int64_t steps_per_epoch = static_cast<std::int64_t>(
      (n_train + static_cast<std::size_t>(cfg.batch) - 1) / static_cast<std::size_t>(cfg.batch));
  const std::int64_t total =
      cfg.steps > 0 ? cfg.steps : static_cast<std::int64_t>(cfg.epochs) * steps_per_epoch;
  const std::int64_t start = st.step;

  TrainResult res;
  res.run_dir = cfg.out;
  res.start_step = start;
  res.total_steps = total;
  res.log_csv = cfg.out / "log.csv";
  res.curves_png = cfg.out / "curves.png";
  res.final_weights = cfg.out / "final.safetensors";
  res.best_val = best_val;
  res.best_step = best_step;
  if (resume_ckpt) res.last_checkpoint = *resume_ckpt;
  if (fs::exists(cfg.out / "best.safetensors")) res.best_checkpoint = cfg.out / "best.safetensors";

  auto& ctx = Context::global();
  r.say(fmt::format(
      "train {} on [{}] {}: {} training samples from {} ({}), {} validation; crop {}x{} (HxW), batch {}, "
      "steps {} -> {}, lr {:g}, weight decay {:g}, clip {:g}, lr decay {:g}/epoch, loss {}, OP weight "
      "{:g} (alpha1 {:g}, alpha2 {:g}, beta {:g}), despecular {}, seed {}\n",
      cfg.model, ctx.device().id(), ctx.device().name, n_train, cfg.data.string(), train_src.dataset().kind(),
      val_split_idx.size() + val_ext_idx.size(), cfg.crop_h, cfg.crop_w, cfg.batch, start, total, cfg.lr,
      cfg.weight_decay, cfg.clip, cfg.lr_decay, cfg.loss.sttrWeightsString(), cfg.loss.op_weight,
      cfg.loss.op.alpha1, cfg.loss.op.alpha2, cfg.loss.op.beta, cfg.despecular.method, cfg.seed));
  if (n_train == 0) throw Error(fmt::format("--data {}: no training sample", cfg.data.string()));

  CsvLog log(res.log_csv, kColumns, resume_ckpt ? start : -1);

  auto runValidation = [&]() {
    model.eval();
    DepthMetrics dm;
    DisparityMetrics pm;
    ValResult v;
    v.frames = validateInto(model, train_src, val_split_idx, max_depth, dm, pm);
    if (val_ext) v.frames += validateInto(model, *val_ext, val_ext_idx, max_depth, dm, pm);
    model.train();
    if (dm.count == 0)
      v.frames = 0;  // nothing evaluated (e.g. every GT beyond max_depth): not a "best" of 0 mm
    if (v.frames > 0) {
      v.mae_mm = dm.mae();
      v.rmse_mm = dm.rmse();
      v.epe_px = pm.epe();
      v.bad3 = pm.badRate();
    }
    return v;
  };

  auto saveCheckpoint = [&](std::int64_t step, const std::optional<ValResult>& val) {
    st.step = step;
    st.rng = rng.state();
    st.extra["order"] = joinIndices(order);
    st.extra["pos"] = std::to_string(pos);
    st.extra["skipped"] = std::to_string(skipped);
    st.extra["config"] = describeConfig(cfg);
    std::optional<double> metric;
    if (val && val->valid()) {
      metric = val->mae_mm;
      if (!st.has_best || val->mae_mm < st.best_metric) {
        best_val = *val;
        best_step = step;
        st.extra["best_step"] = std::to_string(step);
        st.extra["best_val"] = valString(*val);
      }
    }
    res.last_checkpoint = keeper.save(model, opt, st, metric);
    if (best_step >= 0 && fs::exists(cfg.out / "best.safetensors"))
      res.best_checkpoint = cfg.out / "best.safetensors";
  };

  std::optional<Progress> progress;
  if (!cfg.quiet) progress.emplace(total, start, cfg.progress_interval_s);
  std::int64_t step = start;
  std::int64_t consecutive_skips = 0;
  double seconds = 0;
  while (step < total) {
    const auto t0 = std::chrono::steady_clock::now();
    const std::int64_t s = step + 1;
    // --- the batch: the next samples of the epoch order that have GT in their crop
    std::vector<data::Sample> samples;
    std::vector<std::string> names;
    while (static_cast<int>(samples.size()) < cfg.batch) {
      if (pos >= order.size()) {
        order.resize(n_train);
        std::iota(order.begin(), order.end(), std::size_t{0});
        for (std::size_t i = n_train; i > 1; --i) {  // Fisher-Yates
          std::swap(order[i - 1],
                    order[static_cast<std::size_t>(rng.uniformInt(0, static_cast<std::int64_t>(i) - 1))]);
        }
        pos = 0;
      }
      const std::size_t idx = order[pos++];
      const data::Sample full = train_src.load(idx);
      data::Sample aug;
      if (!full.hasGt() || !augmentTrainSample(full, cfg.crop_h, cfg.crop_w, cfg.augment, rng, aug)) {
        ++skipped;
        if (++consecutive_skips > static_cast<std::int64_t>(n_train) * 2) {
          throw Error(
              fmt::format("--data {}: {} samples in a row have no valid GT in their crop (last: {}); "
                          "nothing to train on",
                          cfg.data.string(), consecutive_skips, full.name));
        }
        continue;
      }
      consecutive_skips = 0;
      names.push_back(aug.name);
      samples.push_back(std::move(aug));
    }
    std::string sample_names;
    for (std::size_t i = 0; i < names.size(); ++i) sample_names += (i ? ", " : "") + names[i];

    const double epoch = static_cast<double>(step / steps_per_epoch);
    const float lr = static_cast<float>(cfg.lr * std::pow(cfg.lr_decay, epoch));
    opt.setLr(lr);
    const SttrBatch batch = makeSttrBatch(samples);
    const SttrObjective obj = sttrObjective(model, batch, cfg.loss, /*always_op=*/true);
    Tensor total_loss = obj.total;
    if (cfg.debug_nan_step == s) total_loss = scale(total_loss, std::numeric_limits<float>::quiet_NaN());

    // A non-finite loss or gradient norm: logged (loss, and the norm when known), reported, nothing stepped.
    auto fail = [&](const std::string& what, double value, double loss_value, double grad_norm) {
      clearTape();
      const double nan = std::numeric_limits<double>::quiet_NaN();
      log.row({static_cast<double>(s), epoch, lr, loss_value, nan, nan, nan, nan, nan, nan, nan, grad_norm});
      writeCurves(res.log_csv, res.curves_png);
      const std::string last =
          keeper.latest() ? keeper.latest()->string() : std::string("none (no checkpoint was written yet)");
      throw NonFiniteError(
          fmt::format(
              "step {}: non-finite {} ({}) on sample {} of {}; training stopped before the optimizer step, "
              "the weights are untouched. Last good checkpoint: {}",
              s, what, value, sample_names, cfg.data.string(), last),
          s, sample_names);
    };
    const double loss_v = total_loss.item();
    if (!std::isfinite(loss_v)) fail("loss", loss_v, loss_v, std::numeric_limits<double>::quiet_NaN());
    opt.zeroGrad();
    total_loss.backward();
    Tensor norm;
    const Tensor coef = clipGradNorm(opt.params(), cfg.clip, &norm);
    const double gn = norm.item();
    if (!std::isfinite(gn)) fail("gradient norm", gn, loss_v, gn);
    opt.step(coef);
    step = s;

    const double rr = obj.sttr.rr.item(), l1r = obj.sttr.l1_raw.item(), l1 = obj.sttr.l1.item(),
                 occ = obj.sttr.occ_be.item();
    const double op = finiteOr(obj.op, NAN), p2p = finiteOr(obj.p2p, NAN), n2n = finiteOr(obj.n2n, NAN);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    seconds += dt;
    res.last_loss = loss_v;

    std::optional<ValResult> val;
    if (has_val && ((cfg.val_every > 0 && step % cfg.val_every == 0) || step == total)) {
      val = runValidation();
      res.final_val = *val;
      r.say(
          fmt::format("val step {}: MAE {:.3f} mm, RMSE {:.3f} mm, EPE {:.3f} px, >3px {:.2f}% ({} frames)\n",
                      step, val->mae_mm, val->rmse_mm, val->epe_px, 100 * val->bad3, val->frames));
    }
    if (step % cfg.log_every == 0 || step == total || val) {
      std::vector<double> row = {
          static_cast<double>(step),   epoch, lr, loss_v, rr, l1r, l1, occ, op, p2p, n2n, gn, dt,
          static_cast<double>(skipped)};
      if (val) {
        row.insert(row.end(), {val->mae_mm, val->rmse_mm, val->epe_px, val->bad3});
      }
      log.row(row);
    }
    if (progress) {
      std::vector<std::pair<std::string, double>> shown = {{"loss", loss_v}, {"rr", rr}, {"l1", l1}};
      if (std::isfinite(op)) shown.emplace_back("op", op);
      shown.emplace_back("lr", lr);
      if (skipped > 0) shown.emplace_back("skipped", static_cast<double>(skipped));
      progress->update(step, shown);
    }
    if (cfg.on_step) {
      cfg.on_step({step, total, loss_v, rr, l1r, l1, occ, op, p2p, n2n, gn, lr, dt});
    }
    if (step % cfg.checkpoint_every == 0 || step == total || val) {
      saveCheckpoint(step, val);
      writeCurves(res.log_csv, res.curves_png);
    }
  }
  if (start >= total) {
    r.say(fmt::format("the run is already at step {} of {}; nothing to train\n", start, total));
  }
  nets::saveSttrWeights(
      model, res.final_weights,
      {{"step", std::to_string(step)}, {"seed", std::to_string(cfg.seed)}, {"config", describeConfig(cfg)}});
  if (!fs::exists(res.curves_png)) writeCurves(res.log_csv, res.curves_png);
  res.final_step = step;
  res.skipped = skipped;
  res.best_val = best_val;
  res.best_step = best_step;
  if (step > start) res.seconds_per_step = seconds / static_cast<double>(step - start);
  r.say(fmt::format(
      "train: step {} of {} ({} samples skipped for lack of GT){}; weights {}, last checkpoint {}{}\n", step,
      total, skipped,
      std::isfinite(res.seconds_per_step) ? fmt::format(", {:.2f} s/step", res.seconds_per_step)
                                          : std::string(),
      res.final_weights.string(), res.last_checkpoint.string(),
      best_step >= 0 ? fmt::format(", best {} (step {}, val MAE {:.3f} mm)", res.best_checkpoint.string(),
                                   best_step, best_val.mae_mm)
                     : std::string()));
  return res;
}

}  // namespace endodepth::cli

#include "train/trainer.h"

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

#include "data/plot.h"
#include "data/run_log.h"
#include "eval/predict.h"
#include "nets/checkpoint.h"
#include "nets/sttr.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/ops.h"
#include "runtime/optim.h"

namespace fs = std::filesystem;

namespace endodepth::train {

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
  const int ranks = comm ? comm->size() : 1;
  if (batch % ranks != 0) {
    throw Error(
        fmt::format("--batch {}: the global batch must be a multiple of the {} ranks (each takes an "
                    "equal share)",
                    batch, ranks));
  }
  const int share = batch / ranks;
  if (micro_batch < 0 || micro_batch > share || (micro_batch > 0 && share % micro_batch != 0)) {
    throw Error(
        fmt::format("--micro-batch {}: must divide the {} samples each rank takes of --batch {} (0 = "
                    "all of them at once)",
                    micro_batch, share, batch));
  }
  if (check_weights_every < 0)
    throw Error(fmt::format("--check-weights-every {}: must be >= 0", check_weights_every));
  auto sideOk = [](int v) { return v == 0 || v >= nets::kSttrMinSize; };
  if (!sideOk(crop_h) || !sideOk(crop_w)) {
    throw Error(fmt::format("--crop {}x{}: STTR-light needs crops of at least {}x{} (0 = the whole image)",
                            crop_h, crop_w, nets::kSttrMinSize, nets::kSttrMinSize));
  }
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(lr)) throw Error(fmt::format("--lr {}: must be finite and > 0", lr));
  for (const auto& [name, v] :
       {std::pair{"--lr-backbone", lr_backbone}, std::pair{"--lr-regression", lr_regression}}) {
    if (v >= 0 ? !positive(v) : !(v < 0)) throw Error(fmt::format("{} {}: must be finite and > 0", name, v));
  }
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
  specular::parseDespecularMethod(despecular.method);  // net without weights: the shipped network
}

// --- augmentation ------------------------------------------------------------------------------------------------
// --- the trainer -------------------------------------------------------------------------------------------------
namespace {

const std::vector<std::string> kColumns = {"step",   "epoch",   "lr",      "loss",     "rr",      "l1_raw",
                                           "l1",     "occ_be",  "op",      "p2p",      "n2n",     "grad_norm",
                                           "step_s", "skipped", "val_mae", "val_rmse", "val_epe", "val_bad3"};

// Samples of a dataset by index, despecularised once and cached.
class SampleSource {
 public:
  SampleSource(std::unique_ptr<data::Dataset> ds, const specular::Despecularizer* stage, int cache)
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
  const specular::Despecularizer* stage_;
  int cache_;
  std::map<std::size_t, data::Sample> cached_;
};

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
  if (c.val_fill) j["val_fill"] = true;  // the best checkpoint's metric: a resumed run must keep it
  j["crop"] = fmt::format("{}x{}", c.crop_h, c.crop_w);
  j["batch"] = c.batch;
  if (c.micro_batch > 0) j["micro_batch"] = c.micro_batch;
  j["augment"] = c.augment;
  j["lr"] = g(c.lr);
  j["lr_backbone"] = g(c.lr_backbone < 0 ? c.lr : c.lr_backbone);
  j["lr_regression"] = g(c.lr_regression < 0 ? c.lr : c.lr_regression);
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
  const auto [header, rows] = data::CsvLog::read(log);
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

// Accumulates the pixel-weighted metrics of the frames with GT: this rank's share of them (every `ranks`-th
// from `rank`).
std::size_t validateInto(const nets::SttrLight& model, SampleSource& src,
                         const std::vector<std::size_t>& indices, float max_depth, bool fill,
                         DepthMetrics& dm, DisparityMetrics& pm, int rank = 0, int ranks = 1) {
  std::size_t frames = 0;
  for (std::size_t k = static_cast<std::size_t>(rank); k < indices.size();
       k += static_cast<std::size_t>(ranks)) {
    const std::size_t i = indices[k];
    const data::Sample s = src.load(i);
    if (!s.hasGt()) continue;
    eval::SttrPrediction p = eval::predictSttr(model, s.left, s.right, s.camera);
    if (fill) eval::fillOccluded(p, s.camera);
    const eval::FrameMetrics f = eval::frameMetrics(p.disparity, p.depth, p.occlusion, s, max_depth);
    dm.merge(f.depth);
    pm.merge(f.disp);
    ++frames;
  }
  return frames;
}

// One training run: the state that the loop below advances and that every checkpoint stores. Each method is one
// named step of the loop in runTraining.
class TrainingRun {
 public:
  explicit TrainingRun(const TrainConfig& config)
      : cfg_(config), say_{cfg_}, comm_(config.comm ? config.comm : singleProcess()) {
    writer_ = comm_->rank() == 0;
    if (!writer_) cfg_.quiet = true;  // rank 0 alone prints progress and writes the run folder
    share_ = cfg_.batch / comm_->size();
    micro_ = cfg_.micro_batch > 0 ? cfg_.micro_batch : share_;
  }
  bool writer() const { return writer_; }
  Comm& comm() { return *comm_; }
  // Collective, after the setup: the ranks' flags and starting weights agree (or every rank throws).
  void agreeOnStart();

  // --- setup
  void openRunFolder();
  void openData();
  void buildModel();
  void resumeIfAsked();
  void announce();

  bool done() const { return step_ >= total_; }

  // --- one step
  std::vector<data::Sample> nextBatch();
  void forwardBackward(const std::vector<data::Sample>& samples);
  void reduceGradients();
  void clip();
  void optimizerStep();
  std::optional<ValResult> validateIfDue();
  void log(const std::optional<ValResult>& val);
  void checkpointIfDue(const std::optional<ValResult>& val);
  void checkWeightsIfDue();

  TrainResult finish();

 private:
  // Progress and summaries: stdout, silenced by quiet.
  struct Say {
    const TrainConfig& cfg;
    void operator()(const std::string& text) const {
      if (cfg.quiet) return;
      std::fputs(text.c_str(), stdout);
      std::fflush(stdout);
    }
  };
  // Warnings: stderr, never silenced (quiet silences progress only); rank 0's only.
  void warn(const std::string& text) const {
    if (!writer_) return;
    std::fflush(stdout);
    std::fputs(("warning: " + text).c_str(), stderr);
    std::fflush(stderr);
  }
  [[noreturn]] void failNonFinite(const std::string& what, double value);
  ValResult validate();
  void saveCheckpoint(const std::optional<ValResult>& val);
  std::uint64_t weightChecksum() const;
  void requireSameWeights(const std::string& when);

  TrainConfig cfg_;
  Say say_;
  std::shared_ptr<Comm> comm_;
  bool writer_ = true;
  int share_ = 1, micro_ = 1;  // samples per rank and per forward pass
  std::optional<fs::path> resume_ckpt_;
  std::unique_ptr<nets::CheckpointKeeper> keeper_;
  // data
  std::unique_ptr<specular::Despecularizer> stage_;
  std::unique_ptr<SampleSource> train_src_, val_ext_;
  std::size_t n_train_ = 0;
  std::vector<std::size_t> val_split_idx_, val_ext_idx_;
  bool has_val_ = false;
  float max_depth_ = 0;
  // model and optimizer
  std::unique_ptr<nets::SttrLight> model_;
  AdamWOptions adam_;
  std::unique_ptr<AdamW> opt_;
  // what checkpoints store
  TrainRng rng_{1};
  std::unique_ptr<EpochOrder> order_;
  nets::TrainState st_;
  std::int64_t skipped_ = 0, best_step_ = -1;
  ValResult best_val_;
  // schedule
  std::int64_t steps_per_epoch_ = 1, total_ = 0, start_ = 0, step_ = 0;
  // the current step
  std::chrono::steady_clock::time_point t0_;
  std::string sample_names_;
  double epoch_ = 0, loss_ = 0, grad_norm_ = 0, step_seconds_ = 0, seconds_ = 0;
  float lr_ = 0;
  // The step's logged values: means over the global batch's micro-batches (op / p2p / n2n NaN when undefined).
  struct StepValues {
    double loss = 0, rr = 0, l1_raw = 0, l1 = 0, occ_be = 0, op = NAN, p2p = NAN, n2n = NAN;
  } values_;
  Tensor clip_coef_;
  // Seconds spent reducing gradients, this process: in all, in MPI_Allreduce, waiting for the slowest rank.
  double allreduce_s_ = 0, mpi_s_ = 0, wait_s_ = 0;
  // output
  std::unique_ptr<data::CsvLog> log_;
  std::optional<data::Progress> progress_;
  TrainResult res_;
};

void TrainingRun::openRunFolder() {
  if (cfg_.dataset == "synthetic") cfg_.dataset = "folder";
  if (!cfg_.resume.empty()) {
    // Which checkpoint resumes is decided in resumeIfAsked (the newest one that loads); here only the folder.
    fs::path dir = cfg_.resume;
    if (fs::is_directory(cfg_.resume)) {
      if (!nets::CheckpointKeeper(cfg_.resume, 1).latest()) {
        throw Error(fmt::format("--resume {}: no checkpoint (ckpt_<step>.safetensors) in this folder",
                                cfg_.resume.string()));
      }
    } else {
      dir = cfg_.resume.parent_path().empty() ? fs::path(".") : cfg_.resume.parent_path();
    }
    if (cfg_.out.empty()) cfg_.out = dir;
  }
  if (!writer_)
    return;  // the other ranks read the checkpoint they resume from but write nothing, no folder either
  keeper_ = std::make_unique<nets::CheckpointKeeper>(cfg_.out, cfg_.keep_last);
  std::error_code ec;
  fs::create_directories(cfg_.out, ec);
  if (ec)
    throw Error(fmt::format("--out {}: cannot create the run folder: {}", cfg_.out.string(), ec.message()));
  if (cfg_.resume.empty() && keeper_->latest()) {
    throw Error(
        fmt::format("--out {}: the folder already holds checkpoints of a run; continue it with --resume {} "
                    "or choose another --out",
                    cfg_.out.string(), cfg_.out.string()));
  }
  removeStaleTemporaries(cfg_.out);
}

void TrainingRun::openData() {
  stage_ = std::make_unique<specular::Despecularizer>(cfg_.despecular);
  train_src_ = std::make_unique<SampleSource>(
      data::openDataset(cfg_.data, cfg_.dataset, cfg_.dataset_options), stage_.get(), cfg_.cache_samples);
  const std::size_t n_all = train_src_->dataset().size();
  std::size_t n_heldout = 0;
  if (cfg_.val_split > 0) {
    n_heldout = static_cast<std::size_t>(std::ceil(cfg_.val_split * static_cast<double>(n_all)));
    if (n_heldout >= n_all) {
      throw Error(fmt::format("--val-split {}: holds out all {} samples of --data {}", cfg_.val_split, n_all,
                              cfg_.data.string()));
    }
  }
  n_train_ = n_all - n_heldout;
  if (!cfg_.val_data.empty()) {
    val_ext_ =
        std::make_unique<SampleSource>(data::openDataset(cfg_.val_data, cfg_.dataset, cfg_.dataset_options),
                                       stage_.get(), cfg_.cache_samples);
  }
  // Validation frames: the held-out tail of --data, then --val.
  for (std::size_t i = n_train_; i < n_all; ++i) val_split_idx_.push_back(i);
  if (val_ext_) {
    for (std::size_t i = 0; i < val_ext_->dataset().size(); ++i) val_ext_idx_.push_back(i);
  }
  if (cfg_.val_max_samples > 0) {
    const auto cap = static_cast<std::size_t>(cfg_.val_max_samples);
    if (val_split_idx_.size() > cap) val_split_idx_.resize(cap);
    if (val_split_idx_.size() + val_ext_idx_.size() > cap) val_ext_idx_.resize(cap - val_split_idx_.size());
  }
  has_val_ = !val_split_idx_.empty() || !val_ext_idx_.empty();
  max_depth_ = cfg_.max_depth;
  if (max_depth_ < 0) {
    const std::string kind = train_src_->dataset().kind();
    max_depth_ = kind == "scared" ? 150.0f : kind == "hamlyn" ? 300.0f : 0.0f;
  }
  order_ = std::make_unique<EpochOrder>(n_train_);
}

void TrainingRun::buildModel() {
  nets::Initializer init0(0);
  model_ = std::make_unique<nets::SttrLight>(init0);
  if (!cfg_.init.empty()) {
    try {
      nets::loadSttrWeights(*model_, cfg_.init);
    } catch (const Error& e) {
      throw Error(fmt::format("--init: {}", e.what()));
    }
  } else {
    nets::initSttrWeights(*model_, cfg_.seed);
  }
  model_->train();
  adam_ = AdamWOptions{cfg_.lr, 0.9f, 0.999f, 1e-8f, cfg_.weight_decay};
  opt_ = std::make_unique<AdamW>(model_->parameters(), adam_);
  if (cfg_.lr_backbone >= 0 || cfg_.lr_regression >= 0) {
    std::vector<float> scale;
    for (const auto& [name, p] : model_->namedParameters()) {
      float lr = cfg_.lr;
      if (name.starts_with("backbone.") && cfg_.lr_backbone >= 0) lr = cfg_.lr_backbone;
      if (name.starts_with("regression_head.") && cfg_.lr_regression >= 0) lr = cfg_.lr_regression;
      scale.push_back(lr / cfg_.lr);
    }
    opt_->setLrScale(std::move(scale));
  }
  rng_ = TrainRng(cfg_.seed);
}

void TrainingRun::resumeIfAsked() {
  if (!cfg_.resume.empty()) {
    // Loads one candidate completely (weights, AdamW state, the trainer's RNG, order and counters) or throws;
    // the members change only when every part of it is good.
    auto load = [&](const fs::path& path) {
      const std::string where = path.string();
      nets::TrainState st = nets::loadCheckpoint(path, *model_, *opt_);
      if (st.rng.empty()) throw Error(fmt::format("{}: the checkpoint has no RNG state (train.rng)", where));
      TrainRng rng = rng_;
      rng.setState(st.rng);
      std::size_t pos = 0;
      std::int64_t skipped = 0, best_step = -1;
      try {
        pos = st.extra.count("pos") ? std::stoull(st.extra.at("pos")) : 0;
        skipped = st.extra.count("skipped") ? std::stoll(st.extra.at("skipped")) : 0;
        best_step = st.extra.count("best_step") ? std::stoll(st.extra.at("best_step")) : -1;
      } catch (const std::exception&) {
        throw Error(fmt::format("{}: malformed trainer state (extra.pos / skipped / best_step)", where));
      }
      EpochOrder order = *order_;
      order.restore(st.extra.count("order") ? st.extra.at("order") : "", pos, where);
      st_ = std::move(st);
      rng_ = rng;
      *order_ = order;
      skipped_ = skipped;
      best_step_ = best_step;
      best_val_ = st_.extra.count("best_val") ? parseVal(st_.extra.at("best_val")) : ValResult{};
    };
    const nets::ResumeChoice choice = nets::resumeNewestValid(cfg_.resume, load);
    for (const auto& [path, why] : choice.skipped) {  // `why` names the file
      warn(fmt::format("--resume: skipped a checkpoint that does not load: {}\n", why));
    }
    resume_ckpt_ = choice.checkpoint;
    if (!choice.skipped.empty()) {
      warn(fmt::format("--resume: resuming from {} (step {}), the newest checkpoint that loads\n",
                       resume_ckpt_->string(), st_.step));
    }
    if (const auto it = st_.extra.find("config"); it != st_.extra.end()) {
      const auto before = nlohmann::json::parse(it->second, nullptr, false);
      const auto now = nlohmann::json::parse(describeConfig(cfg_));
      if (before.is_object()) {
        for (const auto& [k, v] : now.items()) {
          if (before.contains(k) && before[k] != v) {
            warn(fmt::format(
                "--resume: {} was {} in the checkpoint and is {} now (the run will differ from an "
                "uninterrupted one)\n",
                k, before[k].dump(), v.dump()));
          }
        }
      }
    }
    if (const auto it = st_.extra.find("world_size");
        it != st_.extra.end() && it->second != std::to_string(comm_->size())) {
      warn(fmt::format(
          "--resume: the checkpoint was written by a run on {} rank(s) and this one has {}: the same "
          "global batches follow, split differently (BatchNorm's groups and the summation order "
          "change, so the run will differ slightly from an uninterrupted one)\n",
          it->second, comm_->size()));
    }
    opt_->setOptions(adam_);  // the command line's settings (the checkpoint's unless changed on purpose)
  }
  steps_per_epoch_ = static_cast<std::int64_t>((n_train_ + static_cast<std::size_t>(cfg_.batch) - 1) /
                                               static_cast<std::size_t>(cfg_.batch));
  total_ = cfg_.steps > 0 ? cfg_.steps : static_cast<std::int64_t>(cfg_.epochs) * steps_per_epoch_;
  start_ = step_ = st_.step;

  res_.run_dir = cfg_.out;
  res_.start_step = start_;
  res_.total_steps = total_;
  res_.log_csv = cfg_.out / "log.csv";
  res_.curves_png = cfg_.out / "curves.png";
  res_.final_weights = cfg_.out / "final.safetensors";
  res_.best_val = best_val_;
  res_.best_step = best_step_;
  if (resume_ckpt_) res_.last_checkpoint = *resume_ckpt_;
  if (fs::exists(cfg_.out / "best.safetensors")) res_.best_checkpoint = cfg_.out / "best.safetensors";
}

void TrainingRun::announce() {
  auto& ctx = Context::global();
  say_(fmt::format(
      "train {} on [{}] {}: {} training samples from {} ({}), {} validation; crop {}x{} (HxW), batch {}, "
      "steps {} -> {}, lr {:g}, weight decay {:g}, clip {:g}, lr decay {:g}/epoch, loss {}, OP weight "
      "{:g} (alpha1 {:g}, alpha2 {:g}, beta {:g}), despecular {}, seed {}\n",
      cfg_.model, ctx.device().id(), ctx.device().name, n_train_, cfg_.data.string(),
      train_src_->dataset().kind(), val_split_idx_.size() + val_ext_idx_.size(), cfg_.crop_h, cfg_.crop_w,
      cfg_.batch, start_, total_, cfg_.lr, cfg_.weight_decay, cfg_.clip, cfg_.lr_decay,
      cfg_.loss.sttrWeightsString(), cfg_.loss.op_weight, cfg_.loss.op.alpha1, cfg_.loss.op.alpha2,
      cfg_.loss.op.beta, cfg_.despecular.method, cfg_.seed));
  if (comm_->distributed()) {
    say_(fmt::format("data parallel: {} ranks, {} samples each of the global batch of {}{}; {}\n",
                     comm_->size(), share_, cfg_.batch,
                     micro_ < share_ ? fmt::format(" in micro-batches of {}", micro_) : std::string(),
                     comm_->describe()));
  }
  if (n_train_ == 0) throw Error(fmt::format("--data {}: no training sample", cfg_.data.string()));
  if (!writer_) return;
  log_ = std::make_unique<data::CsvLog>(res_.log_csv, kColumns, resume_ckpt_ ? start_ : -1);
  if (!cfg_.quiet) progress_.emplace(total_, start_, cfg_.progress_interval_s);
}

// The next samples of the epoch order that have GT in their crop, augmented.
std::vector<data::Sample> TrainingRun::nextBatch() {
  t0_ = std::chrono::steady_clock::now();
  std::vector<data::Sample> samples;
  std::int64_t consecutive_skips = 0;
  sample_names_.clear();
  while (static_cast<int>(samples.size()) < cfg_.batch) {
    const data::Sample full = train_src_->load(order_->next(rng_));
    data::Sample aug;
    if (!full.hasGt() || !augmentTrainSample(full, cfg_.crop_h, cfg_.crop_w, cfg_.augment, rng_, aug)) {
      ++skipped_;
      if (++consecutive_skips > static_cast<std::int64_t>(n_train_) * 2) {
        throw Error(
            fmt::format("--data {}: {} samples in a row have no valid GT in their crop (last: {}); "
                        "nothing to train on",
                        cfg_.data.string(), consecutive_skips, full.name));
      }
      continue;
    }
    consecutive_skips = 0;
    sample_names_ += (samples.empty() ? "" : ", ") + aug.name;
    samples.push_back(std::move(aug));
  }
  return samples;
}

// The learning rate of this epoch; this rank's share of the batch, forward and backward in micro-batches
// (the gradients accumulate on the device); the logged values summed over every rank. A non-finite loss on
// any rank stops every rank before the optimizer step.
void TrainingRun::forwardBackward(const std::vector<data::Sample>& samples) {
  epoch_ = static_cast<double>(step_ / steps_per_epoch_);
  lr_ = static_cast<float>(cfg_.lr * std::pow(cfg_.lr_decay, epoch_));
  opt_->setLr(lr_);
  opt_->zeroGrad();
  const int parts = cfg_.batch / micro_;  // micro-batches of the global batch, over all ranks
  const bool nan_here =
      cfg_.debug_nan_step == step_ + 1 && (cfg_.debug_nan_rank < 0 || cfg_.debug_nan_rank == comm_->rank());
  if (cfg_.debug_fail_step == step_ + 1 && (cfg_.debug_nan_rank < 0 || cfg_.debug_nan_rank == comm_->rank()))
    throw Error(fmt::format("step {}: a failure on this rank (ENDODEPTH_DEBUG_FAIL_STEP)", step_ + 1));
  // loss, rr, l1_raw, l1, occ_be, op, p2p, n2n, micro-batches with an OP loss
  std::vector<double> sums(9, 0.0);
  const auto first = samples.begin() + static_cast<std::ptrdiff_t>(comm_->rank() * share_);
  for (int m = 0; m < share_ / micro_; ++m) {
    const std::vector<data::Sample> part(first + m * micro_, first + (m + 1) * micro_);
    const SttrObjective obj = sttrObjective(*model_, makeSttrBatch(part), cfg_.loss, /*always_op=*/true);
    Tensor total = obj.total;
    if (nan_here) total = scale(total, std::numeric_limits<float>::quiet_NaN());
    sums[0] += total.item();
    sums[1] += obj.sttr.rr.item();
    sums[2] += obj.sttr.l1_raw.item();
    sums[3] += obj.sttr.l1.item();
    sums[4] += obj.sttr.occ_be.item();
    if (obj.op.defined()) {
      sums[5] += obj.op.item();
      sums[6] += finiteOr(obj.p2p, 0.0);
      sums[7] += finiteOr(obj.n2n, 0.0);
      sums[8] += 1;
    }
    // The mean over the micro-batches of the whole batch: each one's loss is a mean over its own pixels.
    if (parts > 1) total = scale(total, 1.0f / static_cast<float>(parts));
    total.backward();
  }
  comm_->allreduceSum(sums.data(), sums.size());
  const double n = static_cast<double>(parts);
  values_ = StepValues{sums[0] / n, sums[1] / n, sums[2] / n, sums[3] / n, sums[4] / n, NAN, NAN, NAN};
  if (sums[8] > 0) {
    values_.op = sums[5] / sums[8];
    values_.p2p = sums[6] / sums[8];
    values_.n2n = sums[7] / sums[8];
  }
  loss_ = values_.loss;
  if (!std::isfinite(loss_)) failNonFinite("loss", loss_);
}

// The gradients summed over the ranks (each rank's are already divided by the number of micro-batches), in
// one flat host bucket: afterwards every rank holds the gradient of the whole batch.
void TrainingRun::reduceGradients() {
  if (!comm_->distributed()) return;
  // The backward pass is still queued on the device: wait for it first, so that the time below is the copies and
  // the reduction alone (waiting for the slowest rank included).
  Context::global().finish();
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<Tensor>& params = opt_->params();
  std::vector<float> bucket;
  std::vector<std::size_t> offsets;
  for (const Tensor& p : params) {
    offsets.push_back(bucket.size());
    const Tensor g = p.grad();
    if (g.defined()) {
      const std::vector<float> h = g.toHost();
      bucket.insert(bucket.end(), h.begin(), h.end());
    } else {
      bucket.resize(bucket.size() + static_cast<std::size_t>(p.numel()), 0.0f);
    }
  }
  using Clock = std::chrono::steady_clock;
  const auto t_wait = Clock::now();
  comm_->barrier();  // (for the timing: the wait for the slowest rank apart from the reduction itself)
  const auto t_mpi = Clock::now();
  comm_->allreduceSum(bucket.data(), bucket.size());
  mpi_s_ += std::chrono::duration<double>(Clock::now() - t_mpi).count();
  wait_s_ += std::chrono::duration<double>(t_mpi - t_wait).count();
  for (std::size_t i = 0; i < params.size(); ++i) {
    const Tensor g = params[i].grad();
    if (!g.defined()) continue;
    const auto begin = bucket.begin() + static_cast<std::ptrdiff_t>(offsets[i]);
    g.copyFromHost(std::vector<float>(begin, begin + static_cast<std::ptrdiff_t>(params[i].numel())));
  }
  allreduce_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Gradient-norm clipping (a non-finite norm stops the run before the optimizer step).
void TrainingRun::clip() {
  Tensor norm;
  clip_coef_ = clipGradNorm(opt_->params(), cfg_.clip, &norm);
  grad_norm_ = norm.item();
  if (!std::isfinite(grad_norm_)) failNonFinite("gradient norm", grad_norm_);
}

void TrainingRun::optimizerStep() {
  opt_->step(clip_coef_);
  ++step_;
  step_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  seconds_ += step_seconds_;
  res_.last_loss = loss_;
}

// A non-finite loss or gradient norm: reported with the newest checkpoint that verifies, nothing stepped and
// nothing logged (log.csv keeps the good steps only).
void TrainingRun::failNonFinite(const std::string& what, double value) {
  clearTape();
  const std::int64_t s = step_ + 1;
  if (writer_) writeCurves(res_.log_csv, res_.curves_png);
  const std::optional<fs::path> good = keeper_ ? keeper_->latestValid() : std::nullopt;
  const std::string last = good ? good->string()
                           : keeper_ && keeper_->latest()
                               ? std::string("none (no checkpoint in the run folder verifies)")
                               : std::string("none (no checkpoint was written yet)");
  throw NonFiniteError(
      fmt::format(
          "step {}: non-finite {} ({}) on sample {} of {}; training stopped before the optimizer step, "
          "the weights are untouched. Last good checkpoint: {}",
          s, what, value, sample_names_, cfg_.data.string(), last),
      s, sample_names_);
}

ValResult TrainingRun::validate() {
  model_->eval();
  DepthMetrics dm;
  DisparityMetrics pm;
  ValResult v;
  const int r = comm_->rank(), n = comm_->size();
  const bool fill = cfg_.val_fill;
  v.frames = validateInto(*model_, *train_src_, val_split_idx_, max_depth_, fill, dm, pm, r, n);
  if (val_ext_) v.frames += validateInto(*model_, *val_ext_, val_ext_idx_, max_depth_, fill, dm, pm, r, n);
  model_->train();
  if (comm_->distributed()) {  // the shards' sums (counts are exact in double up to 2^53)
    std::vector<double> sums = {static_cast<double>(v.frames),
                                static_cast<double>(dm.count),
                                static_cast<double>(dm.invalid_predictions),
                                dm.sum_abs,
                                dm.sum_sq,
                                static_cast<double>(pm.count),
                                static_cast<double>(pm.invalid_predictions),
                                static_cast<double>(pm.bad_pixels),
                                pm.sum_abs};
    comm_->allreduceSum(sums.data(), sums.size());
    auto i64 = [](double x) { return static_cast<std::int64_t>(std::llround(x)); };
    v.frames = static_cast<std::size_t>(i64(sums[0]));
    dm.count = i64(sums[1]);
    dm.invalid_predictions = i64(sums[2]);
    dm.sum_abs = sums[3];
    dm.sum_sq = sums[4];
    pm.count = i64(sums[5]);
    pm.invalid_predictions = i64(sums[6]);
    pm.bad_pixels = i64(sums[7]);
    pm.sum_abs = sums[8];
  }
  if (dm.count == 0)
    v.frames = 0;  // nothing evaluated (e.g. every GT beyond max_depth): not a "best" of 0 mm
  if (v.frames > 0) {
    v.mae_mm = dm.mae();
    v.rmse_mm = dm.rmse();
    v.epe_px = pm.epe();
    v.bad3 = pm.badRate();
  }
  return v;
}

std::optional<ValResult> TrainingRun::validateIfDue() {
  if (!has_val_ ||
      !((cfg_.val_every > 0 && step_ % cfg_.val_every == 0) || (step_ == total_ && cfg_.val_at_end)))
    return std::nullopt;
  const ValResult val = validate();
  res_.final_val = val;
  say_(fmt::format("val step {}: MAE {:.3f} mm, RMSE {:.3f} mm, EPE {:.3f} px, >3px {:.2f}% ({} frames)\n",
                   step_, val.mae_mm, val.rmse_mm, val.epe_px, 100 * val.bad3, val.frames));
  return val;
}

// log.csv, the progress line and the caller's on_step.
void TrainingRun::log(const std::optional<ValResult>& val) {
  const StepValues& o = values_;
  const double rr = o.rr, l1r = o.l1_raw, l1 = o.l1, occ = o.occ_be, op = o.op, p2p = o.p2p, n2n = o.n2n;
  if (log_ && (step_ % cfg_.log_every == 0 || step_ == total_ || val)) {
    std::vector<double> row = {static_cast<double>(step_),
                               epoch_,
                               lr_,
                               loss_,
                               rr,
                               l1r,
                               l1,
                               occ,
                               op,
                               p2p,
                               n2n,
                               grad_norm_,
                               step_seconds_,
                               static_cast<double>(skipped_)};
    if (val) row.insert(row.end(), {val->mae_mm, val->rmse_mm, val->epe_px, val->bad3});
    log_->row(row);
  }
  if (progress_) {
    std::vector<std::pair<std::string, double>> shown = {{"loss", loss_}, {"rr", rr}, {"l1", l1}};
    if (std::isfinite(op)) shown.emplace_back("op", op);
    shown.emplace_back("lr", lr_);
    if (skipped_ > 0) shown.emplace_back("skipped", static_cast<double>(skipped_));
    progress_->update(step_, shown);
  }
  if (cfg_.on_step) {
    cfg_.on_step({step_, total_, loss_, rr, l1r, l1, occ, op, p2p, n2n, grad_norm_, lr_, step_seconds_});
  }
}

void TrainingRun::saveCheckpoint(const std::optional<ValResult>& val) {
  st_.step = step_;
  st_.rng = rng_.state();
  st_.extra["order"] = order_->orderString();
  st_.extra["pos"] = std::to_string(order_->position());
  st_.extra["skipped"] = std::to_string(skipped_);
  st_.extra["config"] = describeConfig(cfg_);
  st_.extra["world_size"] = std::to_string(comm_->size());
  std::optional<double> metric;
  if (val && val->valid()) {
    metric = val->mae_mm;
    if (!st_.has_best || val->mae_mm < st_.best_metric) {
      best_val_ = *val;
      best_step_ = step_;
      st_.extra["best_step"] = std::to_string(step_);
      st_.extra["best_val"] = valString(*val);
    }
  }
  res_.last_checkpoint = keeper_->save(*model_, *opt_, st_, metric);
  if (best_step_ >= 0 && fs::exists(cfg_.out / "best.safetensors"))
    res_.best_checkpoint = cfg_.out / "best.safetensors";
}

void TrainingRun::checkpointIfDue(const std::optional<ValResult>& val) {
  if (!writer_) return;
  if (step_ % cfg_.checkpoint_every == 0 || step_ == total_ || val) {
    saveCheckpoint(val);
    writeCurves(res_.log_csv, res_.curves_png);
  }
}

std::uint64_t TrainingRun::weightChecksum() const {
  std::uint64_t h = 1469598103934665603ULL;
  for (const Tensor& p : opt_->params()) h = checksum(p.toHost(), h);
  return h;
}

// Collective: throws on every rank when the ranks' weights differ.
void TrainingRun::requireSameWeights(const std::string& when) {
  if (!comm_->distributed()) return;
  const std::vector<std::string> all = comm_->allgather(fmt::format("{:016x}", weightChecksum()));
  std::string differ;
  for (std::size_t r = 1; r < all.size(); ++r) {
    if (all[r] != all[0]) differ += fmt::format("{}rank {} ({})", differ.empty() ? "" : ", ", r, all[r]);
  }
  if (!differ.empty()) {
    throw CollectiveError(
        fmt::format("{}: the ranks' weights differ: rank 0 has checksum {}, {}", when, all[0], differ));
  }
}

void TrainingRun::agreeOnStart() {
  if (!comm_->distributed()) return;
  // Every flag that shapes the run, as this rank parsed it.
  nlohmann::json j = nlohmann::json::parse(describeConfig(cfg_));
  j["steps"] = cfg_.steps;
  j["epochs"] = cfg_.epochs;
  j["micro_batch"] = cfg_.micro_batch;
  j["out"] = cfg_.out.string();
  j["resume"] = cfg_.resume.string();
  j["init"] = cfg_.init.string();
  j["val_every"] = cfg_.val_every;
  j["val_max"] = cfg_.val_max_samples;
  j["checkpoint_every"] = cfg_.checkpoint_every;
  j["check_weights_every"] = cfg_.check_weights_every;
  j["start_step"] = start_;
  const std::vector<std::string> all = comm_->allgather(j.dump());
  const nlohmann::json first = nlohmann::json::parse(all[0]);
  std::string differ;
  for (std::size_t r = 1; r < all.size(); ++r) {
    const nlohmann::json other = nlohmann::json::parse(all[r]);
    for (const auto& [k, v] : first.items()) {
      if (!other.contains(k) || other[k] != v) {
        differ += fmt::format("{}{} is {} on rank 0 but {} on rank {}", differ.empty() ? "" : "; ", k,
                              v.dump(), other.contains(k) ? other[k].dump() : std::string("unset"), r);
      }
    }
  }
  if (!differ.empty())
    throw CollectiveError(
        fmt::format("the ranks disagree on the flags: {} (start every rank with the same "
                    "command line)",
                    differ));
  requireSameWeights(
      fmt::format("at step {}, before training (a resumed run needs the run folder on a file "
                  "system every rank sees)",
                  start_));
}

void TrainingRun::checkWeightsIfDue() {
  if (cfg_.check_weights_every > 0 && step_ % cfg_.check_weights_every == 0)
    requireSameWeights(fmt::format("at step {}", step_));
}

TrainResult TrainingRun::finish() {
  if (start_ >= total_) {
    warn(fmt::format("the run is already at step {} of {}; nothing to train\n", start_, total_));
  }
  if (writer_) {
    nets::saveSttrWeights(*model_, res_.final_weights,
                          {{"step", std::to_string(step_)},
                           {"seed", std::to_string(cfg_.seed)},
                           {"config", describeConfig(cfg_)}});
    if (!fs::exists(res_.curves_png)) writeCurves(res_.log_csv, res_.curves_png);
  }
  res_.final_step = step_;
  res_.skipped = skipped_;
  res_.best_val = best_val_;
  res_.best_step = best_step_;
  if (step_ > start_) {
    res_.seconds_per_step = seconds_ / static_cast<double>(step_ - start_);
    res_.allreduce_seconds_per_step = allreduce_s_ / static_cast<double>(step_ - start_);
    res_.mpi_allreduce_seconds_per_step = mpi_s_ / static_cast<double>(step_ - start_);
    res_.rank_wait_seconds_per_step = wait_s_ / static_cast<double>(step_ - start_);
  }
  say_(fmt::format(
      "train: step {} of {} ({} samples skipped for lack of GT){}; weights {}, last checkpoint {}{}\n", step_,
      total_, skipped_,
      std::isfinite(res_.seconds_per_step)
          ? fmt::format(
                ", {:.2f} s/step{}", res_.seconds_per_step,
                comm_->distributed()
                    ? fmt::format(" ({:.3f} s of it reducing gradients over {} ranks: {:.4f} s in "
                                  "MPI_Allreduce, {:.4f} s waiting for the slowest rank, the rest "
                                  "copies)",
                                  res_.allreduce_seconds_per_step, comm_->size(),
                                  res_.mpi_allreduce_seconds_per_step, res_.rank_wait_seconds_per_step)
                    : std::string())
          : std::string(),
      res_.final_weights.string(), res_.last_checkpoint.string(),
      best_step_ >= 0 ? fmt::format(", best {} (step {}, val MAE {:.3f} mm)", res_.best_checkpoint.string(),
                                    best_step_, best_val_.mae_mm)
                      : std::string()));
  return res_;
}

}  // namespace

TrainResult runTraining(const TrainConfig& config) {
  config.validate();
  const TrainingPoolBound pool_bound;
  TrainingRun run(config);
  // A run folder this call creates is removed again when the setup fails (data, weights, device), so a failed
  // start leaves nothing behind; once steps run, the folder holds the run's checkpoints and stays.
  std::error_code ec;
  const bool fresh = run.writer() && !config.out.empty() && !fs::exists(config.out, ec);
  // Under MPI a setup error on any rank stops every rank (agree); the ranks' flags and weights must match.
  std::string setup_error;
  try {
    run.openRunFolder();
    run.openData();
    run.buildModel();
    run.resumeIfAsked();
    run.announce();
  } catch (const Error& e) {
    if (!run.comm().distributed()) {
      if (fresh) fs::remove_all(config.out, ec);
      throw;
    }
    setup_error = e.what();
  }
  try {
    agree(run.comm(), setup_error);
    run.agreeOnStart();
  } catch (...) {
    if (fresh) fs::remove_all(config.out, ec);
    throw;
  }
  while (!run.done()) {
    const std::vector<data::Sample> batch = run.nextBatch();
    run.forwardBackward(batch);
    run.reduceGradients();
    run.clip();
    run.optimizerStep();
    const std::optional<ValResult> val = run.validateIfDue();
    run.log(val);
    run.checkpointIfDue(val);
    run.checkWeightsIfDue();
  }
  return run.finish();
}

}  // namespace endodepth::train

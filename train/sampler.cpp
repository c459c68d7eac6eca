#include "train/sampler.h"

#include <fmt/core.h>

#include <numeric>
#include <sstream>

#include "runtime/error.h"

namespace endodepth::train {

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

std::size_t EpochOrder::next(TrainRng& rng) {
  if (pos_ >= order_.size()) {
    order_.resize(n_);
    std::iota(order_.begin(), order_.end(), std::size_t{0});
    for (std::size_t i = n_; i > 1; --i) {  // Fisher-Yates
      std::swap(order_[i - 1],
                order_[static_cast<std::size_t>(rng.uniformInt(0, static_cast<std::int64_t>(i) - 1))]);
    }
    pos_ = 0;
  }
  return order_[pos_++];
}

std::string EpochOrder::orderString() const {
  std::string s;
  for (std::size_t i = 0; i < order_.size(); ++i) {
    if (i > 0) s += ',';
    s += std::to_string(order_[i]);
  }
  return s;
}

void EpochOrder::restore(const std::string& order, std::size_t position, const std::string& where) {
  std::vector<std::size_t> v;
  std::stringstream ss(order);
  std::string t;
  try {
    while (std::getline(ss, t, ',')) {
      if (!t.empty()) v.push_back(static_cast<std::size_t>(std::stoull(t)));
    }
  } catch (const std::exception&) {
    throw Error(fmt::format("{}: malformed sample order in the checkpoint", where));
  }
  for (std::size_t i : v) {
    if (i >= n_) {
      throw Error(
          fmt::format("{}: its sample order refers to sample {} but the data has {} training samples "
                      "(resume with the same data and split)",
                      where, i, n_));
    }
  }
  order_ = std::move(v);
  pos_ = position;
}

}  // namespace endodepth::train

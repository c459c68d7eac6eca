// Where the trainers' randomness comes from: one serialisable RNG with portable draws, and the epoch order
// (a Fisher-Yates shuffle per epoch) with its position, both stored in every checkpoint so that a resumed run
// draws exactly what the uninterrupted run would.
#pragma once

#include <cstddef>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

namespace endodepth::train {

// The trainer's random source: std::mt19937_64 with portable draws (no std:: distributions), serialisable.
class TrainRng {
 public:
  explicit TrainRng(std::uint64_t seed);
  std::uint64_t next();
  double uniform();                                           // [0, 1)
  double uniform(double lo, double hi);                       // [lo, hi)
  std::int64_t uniformInt(std::int64_t lo, std::int64_t hi);  // [lo, hi], inclusive
  std::string state() const;
  void setState(const std::string& state);  // throws Error on a malformed state

 private:
  std::mt19937_64 gen_;
};

// The order in which an epoch visits `n` samples: a new Fisher-Yates shuffle (drawn from the RNG) whenever the
// previous order is used up.
class EpochOrder {
 public:
  explicit EpochOrder(std::size_t n) : n_(n) {}
  // The next sample index (shuffles a new epoch first when needed).
  std::size_t next(TrainRng& rng);
  std::size_t size() const { return n_; }

  // "i,j,k,..." and the position in it, as checkpoints store them; `restore` throws naming `where` when the
  // text is malformed or names a sample >= size().
  std::string orderString() const;
  std::size_t position() const { return pos_; }
  void restore(const std::string& order, std::size_t position, const std::string& where);

 private:
  std::size_t n_;
  std::vector<std::size_t> order_;
  std::size_t pos_ = 0;
};

}  // namespace endodepth::train

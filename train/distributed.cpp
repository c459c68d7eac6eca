#include "train/distributed.h"

#include <fmt/format.h>

#include <climits>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mutex>

#ifdef ENDODEPTH_HAVE_MPI
#include <mpi.h>
#endif

namespace endodepth::train {

namespace {

class SingleComm final : public Comm {
 public:
  int rank() const override { return 0; }
  int size() const override { return 1; }
  int localRank() const override { return 0; }
  std::string describe() const override { return "single process"; }
  void allreduceSum(float*, std::size_t) override {}
  void allreduceSum(double*, std::size_t) override {}
  std::vector<std::string> allgather(const std::string& s) override { return {s}; }
  void barrier() override {}
  [[noreturn]] void abort(int code) override {
    std::fflush(nullptr);
    std::_Exit(code);
  }
};

const char* envOr(const char* name) {
  const char* v = std::getenv(name);
  return v != nullptr && *v != '\0' ? v : nullptr;
}

#ifdef ENDODEPTH_HAVE_MPI
// MPI_Allreduce takes an int count: large buckets go in slices.
constexpr std::size_t kMaxSlice = static_cast<std::size_t>(INT_MAX / 2);

[[noreturn]] void mpiFail(const char* what, int rc) {
  char text[MPI_MAX_ERROR_STRING] = {0};
  int len = 0;
  MPI_Error_string(rc, text, &len);
  throw Error(fmt::format("MPI: {} failed: {}", what, std::string(text, static_cast<std::size_t>(len))));
}

class MpiComm final : public Comm {
 public:
  MpiComm() {
    int provided = 0;
    int rc = MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided);
    if (rc != MPI_SUCCESS) mpiFail("MPI_Init_thread", rc);
    // Errors come back as codes (turned into Error below) instead of aborting inside MPI.
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
    MPI_Comm local;
    MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, rank_, MPI_INFO_NULL, &local);
    MPI_Comm_rank(local, &local_rank_);
    MPI_Comm_free(&local);
    char version[MPI_MAX_LIBRARY_VERSION_STRING] = {0};
    int len = 0;
    MPI_Get_library_version(version, &len);
    library_ = std::string(version, static_cast<std::size_t>(len));
    if (const auto nl = library_.find_first_of(",\n"); nl != std::string::npos) library_.resize(nl);
  }
  ~MpiComm() override { finalize(); }
  void finalize() {
    int done = 0;
    MPI_Finalized(&done);
    if (done == 0) MPI_Finalize();
  }
  int rank() const override { return rank_; }
  int size() const override { return size_; }
  int localRank() const override { return local_rank_; }
  std::string describe() const override {
    return fmt::format("MPI rank {} of {} (local rank {}; {})", rank_, size_, local_rank_, library_);
  }
  void allreduceSum(float* data, std::size_t n) override {
    for (std::size_t off = 0; off < n; off += kMaxSlice) {
      const int count = static_cast<int>(std::min(kMaxSlice, n - off));
      const int rc = MPI_Allreduce(MPI_IN_PLACE, data + off, count, MPI_FLOAT, MPI_SUM, MPI_COMM_WORLD);
      if (rc != MPI_SUCCESS) mpiFail("MPI_Allreduce", rc);
    }
  }
  void allreduceSum(double* data, std::size_t n) override {
    for (std::size_t off = 0; off < n; off += kMaxSlice) {
      const int count = static_cast<int>(std::min(kMaxSlice, n - off));
      const int rc = MPI_Allreduce(MPI_IN_PLACE, data + off, count, MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD);
      if (rc != MPI_SUCCESS) mpiFail("MPI_Allreduce", rc);
    }
  }
  std::vector<std::string> allgather(const std::string& s) override {
    int len = static_cast<int>(s.size());
    std::vector<int> lens(static_cast<std::size_t>(size_));
    int rc = MPI_Allgather(&len, 1, MPI_INT, lens.data(), 1, MPI_INT, MPI_COMM_WORLD);
    if (rc != MPI_SUCCESS) mpiFail("MPI_Allgather", rc);
    std::vector<int> displs(lens.size());
    int total = 0;
    for (std::size_t r = 0; r < lens.size(); ++r) {
      displs[r] = total;
      total += lens[r];
    }
    std::string all(static_cast<std::size_t>(total), '\0');
    rc = MPI_Allgatherv(s.data(), len, MPI_CHAR, all.data(), lens.data(), displs.data(), MPI_CHAR,
                        MPI_COMM_WORLD);
    if (rc != MPI_SUCCESS) mpiFail("MPI_Allgatherv", rc);
    std::vector<std::string> out;
    for (std::size_t r = 0; r < lens.size(); ++r)
      out.push_back(all.substr(static_cast<std::size_t>(displs[r]), static_cast<std::size_t>(lens[r])));
    return out;
  }
  void barrier() override {
    const int rc = MPI_Barrier(MPI_COMM_WORLD);
    if (rc != MPI_SUCCESS) mpiFail("MPI_Barrier", rc);
  }
  [[noreturn]] void abort(int code) override {
    std::fflush(nullptr);
    MPI_Abort(MPI_COMM_WORLD, code);
    std::_Exit(code);
  }

 private:
  int rank_ = 0, size_ = 1, local_rank_ = 0;
  std::string library_;
};
#endif

std::mutex g_mutex;
std::shared_ptr<Comm> g_world;

}  // namespace

void agree(Comm& comm, const std::string& error) {
  if (!comm.distributed()) {
    if (!error.empty()) throw CollectiveError(error);
    return;
  }
  const std::vector<std::string> all = comm.allgather(error);
  std::string text;
  for (std::size_t r = 0; r < all.size(); ++r) {
    if (all[r].empty()) continue;
    text += fmt::format("{}rank {}: {}", text.empty() ? "" : "\n", r, all[r]);
  }
  if (!text.empty()) throw CollectiveError(text);
}

bool builtWithMpi() {
#ifdef ENDODEPTH_HAVE_MPI
  return true;
#else
  return false;
#endif
}

bool launchedByMpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "PMI_RANK", "MPI_LOCALNRANKS"}) {
    if (envOr(v) != nullptr) return true;
  }
  return false;
}

std::shared_ptr<Comm> singleProcess() {
  return std::make_shared<SingleComm>();
}

std::shared_ptr<Comm> worldComm() {
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (g_world) return g_world;
  if (!launchedByMpi()) {
    g_world = singleProcess();
    return g_world;
  }
#ifdef ENDODEPTH_HAVE_MPI
  g_world = std::make_shared<MpiComm>();
  return g_world;
#else
  const char* n = envOr("OMPI_COMM_WORLD_SIZE");
  if (n == nullptr) n = envOr("PMI_SIZE");
  if (n != nullptr && std::strcmp(n, "1") != 0) {
    throw Error(fmt::format(
        "started by an MPI launcher with {} ranks, but this endodepth was built without MPI (install "
        "libopenmpi-dev and rebuild; docs/distributed.md)",
        n));
  }
  g_world = singleProcess();
  return g_world;
#endif
}

void shutdownWorld() {
  const std::lock_guard<std::mutex> lock(g_mutex);
#ifdef ENDODEPTH_HAVE_MPI
  if (auto* m = dynamic_cast<MpiComm*>(g_world.get())) m->finalize();
#endif
}

std::uint64_t checksum(const std::vector<float>& data, std::uint64_t seed) {
  std::uint64_t h = seed;
  const auto* p = reinterpret_cast<const unsigned char*>(data.data());
  for (std::size_t i = 0; i < data.size() * sizeof(float); ++i) {
    h ^= p[i];
    h *= 1099511628211ULL;
  }
  return h;
}

}  // namespace endodepth::train

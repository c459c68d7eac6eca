// endodepth_fuzz: a seeded mutation loop over one parser (tests/fuzz/fuzz_targets.h), with g++ and without
// libFuzzer, run by CTest with a short budget (label fuzz) and by hand for longer.
//
//   endodepth_fuzz --target pfm --seconds 12 --seed 1 [--corpus DIR] [--regressions DIR] [--out DIR]
//   endodepth_fuzz --target pfm --replay FILE...
//   endodepth_fuzz --target pfm --write-seeds DIR     (the seeds as files, e.g. a libFuzzer corpus)
//
// First every file in the regression folder (default tests/fuzz/regressions/<target>/) is replayed, then the
// seeds (generated in code, plus --corpus DIR) are mutated for --seconds: byte flips, random bytes, insertions,
// deletions, truncations, duplicated ranges, splices of two inputs, "interesting" integers in binary and as text
// (0, -1, 2^31-1, 2^63, huge lengths, NaN, Inf) and format tokens. Inputs that parse, or that are rejected with
// a message not seen before, join the pool. A finding (an exception other than endodepth::Error, a crash, a
// sanitizer report, an allocation above --max-alloc-mb, an input running over --timeout) stops the run with exit
// status 1 and writes the input to a file whose path is printed.
#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <set>
#include <string>
#include <typeinfo>
#include <vector>

#include "runtime/error.h"
#include "tests/fuzz/fuzz_targets.h"

#if defined(__SANITIZE_ADDRESS__)
#define ENDODEPTH_FUZZ_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define ENDODEPTH_FUZZ_ASAN 1
#endif
#endif

#ifdef ENDODEPTH_FUZZ_ASAN
#include <sanitizer/common_interface_defs.h>
#endif

namespace fs = std::filesystem;

namespace {

// ---------------------------------------------------------------------------- the input being run, for crashes
// Kept where a signal handler or the sanitizer's death callback can write it out without allocating.
const std::string* g_input = nullptr;
char g_crash_path[4096] = {0};
volatile sig_atomic_t g_in_parser = 0;

void say(const char* s) {
  ssize_t r = ::write(2, s, std::strlen(s));
  (void)r;
}

// The input about to run goes to the finding file first, so that any death (a UBSan report, a stack overflow, a
// kill from CTest's timeout) leaves it there; a clean end removes the file.
void writeInput() {
  if (g_input == nullptr || g_crash_path[0] == 0) return;
  const int fd = ::open(g_crash_path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd >= 0) {
    ssize_t r = ::write(fd, g_input->data(), g_input->size());
    (void)r;
    ::close(fd);
  }
}

void dumpInput(const char* why) {
  if (g_input == nullptr || g_crash_path[0] == 0) return;
  say("\nFINDING: ");
  say(why);
  say("; input written to ");
  say(g_crash_path);
  say("\n");
}

void onSignal(int sig) {
  dumpInput(sig == SIGALRM ? "the parser ran over --timeout (a hang)" : "the parser crashed (signal)");
  if (sig == SIGALRM) ::_exit(1);
  ::signal(sig, SIG_DFL);
  ::raise(sig);
}

#ifdef ENDODEPTH_FUZZ_ASAN
void onSanitizerDeath() {
  dumpInput("a sanitizer report (above)");
}
#else
// --------------------------------------------------- allocations above the limit (builds without a sanitizer)
// malloc and posix_memalign (OpenCV's allocator) are wrapped while a parser runs; with ASan its own
// max_allocation_size_mb (below) does the same.
std::size_t g_max_alloc = std::size_t(1) << 30;

void checkAllocation(std::size_t n) {
  if (g_in_parser && n > g_max_alloc) {
    g_in_parser = 0;
    char msg[160];
    std::snprintf(msg, sizeof msg, "the parser asked for %zu bytes at once (above --max-alloc-mb)", n);
    dumpInput(msg);
    ::_exit(1);
  }
}
#endif

}  // namespace

#ifdef ENDODEPTH_FUZZ_ASAN
// An allocation above 1 GiB is a finding (allocator_may_return_null=0 makes it a report); ASAN_OPTIONS from the
// environment override single flags.
extern "C" const char* __asan_default_options() {
  return "max_allocation_size_mb=1024:allocator_may_return_null=0";
}
#else
extern "C" {
void* __libc_malloc(std::size_t n);
void* __libc_memalign(std::size_t alignment, std::size_t n);
void* malloc(std::size_t n) noexcept {
  checkAllocation(n);
  return __libc_malloc(n);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t n) noexcept {
  checkAllocation(n);
  void* p = __libc_memalign(alignment, n);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
}
#endif

namespace {

// ---------------------------------------------------------------------------------------------- mutations
const std::vector<std::string>& textTokens() {
  static const std::vector<std::string> t = {"0",
                                             "-1",
                                             "1",
                                             "-0",
                                             "2147483647",
                                             "-2147483648",
                                             "4294967295",
                                             "4294967296",
                                             "9223372036854775807",
                                             "9223372036854775808",
                                             "-9223372036854775809",
                                             "18446744073709551615",
                                             "18446744073709551616",
                                             "99999999999999999999999",
                                             "65536",
                                             "65537",
                                             "1e308",
                                             "1e309",
                                             "-1e309",
                                             "1e-320",
                                             "nan",
                                             "NaN",
                                             "-nan",
                                             "inf",
                                             "Inf",
                                             "-inf",
                                             "infinity",
                                             ".5",
                                             "0x10",
                                             "1e",
                                             "+",
                                             "-",
                                             "e5",
                                             "\"",
                                             "'",
                                             "[",
                                             "]",
                                             "{",
                                             "}",
                                             ":",
                                             ",",
                                             ";",
                                             "=",
                                             "\n",
                                             " ",
                                             "\t",
                                             "\r\n",
                                             "%YAML:1.0\n",
                                             "---\n",
                                             "!!opencv-matrix",
                                             "opencv-matrix",
                                             "type_id",
                                             "rows",
                                             "cols",
                                             "dt",
                                             "data",
                                             "\"d\"",
                                             "\"f\"",
                                             "\"u\"",
                                             "\"3d\"",
                                             "\"2i\"",
                                             "<data>",
                                             "</data>",
                                             "<rows>",
                                             "</rows>",
                                             "<?xml version=\"1.0\"?>",
                                             "<opencv_storage>",
                                             "\"dtype\"",
                                             "\"shape\"",
                                             "\"data_offsets\"",
                                             "\"__metadata__\"",
                                             "\"F32\"",
                                             "\"F64\"",
                                             "\"I64\"",
                                             "\"BF16\"",
                                             "\"BOOL\"",
                                             "\"U8\"",
                                             "null",
                                             "true",
                                             "[]",
                                             "{}",
                                             "[[1,0,0],[0,1,0],[0,0,1]]",
                                             "\"K\"",
                                             "\"fx\"",
                                             "\"baseline_mm\"",
                                             "\"image_size_wh\"",
                                             "\"width\"",
                                             "image_size",
                                             "cam0=",
                                             "doffs=",
                                             "baseline=",
                                             "width=",
                                             "Pf",
                                             "PF",
                                             "\\u0000",
                                             "\\ud800",
                                             "&amp;",
                                             "<!--",
                                             "*a",
                                             "&a ",
                                             "!!",
                                             "...\n"};
  return t;
}

const std::vector<std::uint64_t>& binaryInts() {
  static const std::vector<std::uint64_t> v = {0,
                                               1,
                                               7,
                                               8,
                                               0x7f,
                                               0x80,
                                               0xff,
                                               0x7fff,
                                               0xffff,
                                               0x10000,
                                               0x7fffffff,
                                               0x80000000,
                                               0xffffffff,
                                               0x100000000ull,
                                               0x7fffffffffffffffull,
                                               0x8000000000000000ull,
                                               0xffffffffffffffffull,
                                               (100ull << 20),
                                               (100ull << 20) + 1,
                                               0x7fc00000,  // a float NaN
                                               0x7f800000,  // a float +Inf
                                               0xff800000};
  return v;
}

class Mutator {
 public:
  explicit Mutator(std::uint64_t seed) : rng_(seed) {}

  std::size_t below(std::size_t n) {
    return n == 0 ? 0 : std::uniform_int_distribution<std::size_t>(0, n - 1)(rng_);
  }

  std::string mutate(const std::string& in, const std::vector<std::string>& pool, std::size_t max_len) {
    std::string s = in;
    const std::size_t rounds = 1 + below(below(8) + 1);
    for (std::size_t k = 0; k < rounds; ++k) once(s, pool);
    if (s.size() > max_len) s.resize(max_len);
    return s;
  }

 private:
  void once(std::string& s, const std::vector<std::string>& pool) {
    const std::size_t n = s.size();
    switch (below(12)) {
      case 0:  // flip a bit
        if (n) s[below(n)] ^= static_cast<char>(1u << below(8));
        break;
      case 1:  // a random byte
        if (n) s[below(n)] = static_cast<char>(below(256));
        break;
      case 2: {  // insert random bytes
        std::string r(1 + below(8), '\0');
        for (auto& c : r) c = static_cast<char>(below(256));
        s.insert(below(n + 1), r);
        break;
      }
      case 3:  // delete a range
        if (n) {
          const std::size_t at = below(n);
          s.erase(at, 1 + below(std::min<std::size_t>(n - at, 32)));
        }
        break;
      case 4:  // truncate
        s.resize(below(n + 1));
        break;
      case 5: {  // splice: a prefix of this input and a suffix of another
        const std::string& o = pool[below(pool.size())];
        s = s.substr(0, below(n + 1)) + o.substr(below(o.size() + 1));
        break;
      }
      case 6:  // duplicate a range somewhere else
        if (n) {
          const std::size_t at = below(n);
          const std::string chunk = s.substr(at, 1 + below(std::min<std::size_t>(n - at, 64)));
          s.insert(below(n + 1), chunk);
        }
        break;
      case 7: {  // insert a token
        const auto& t = textTokens();
        s.insert(below(n + 1), t[below(t.size())]);
        break;
      }
      case 8:
      case 9:
        replaceNumber(s);
        break;
      case 10: {  // an interesting integer in binary, little-endian, often at the start (header lengths)
        const auto& v = binaryInts();
        std::uint64_t x = v[below(v.size())];
        if (below(4) == 0) x += n - below(16);  // near the file's size
        const std::size_t width = std::size_t(1) << below(4);
        const std::size_t at = below(3) == 0 ? 0 : below(n + 1);
        if (s.size() < at + width) s.resize(at + width, '\0');
        for (std::size_t i = 0; i < width; ++i) s[at + i] = static_cast<char>((x >> (8 * i)) & 0xff);
        break;
      }
      default: {  // replace a token-sized range with a token
        const auto& t = textTokens();
        if (n) {
          const std::size_t at = below(n);
          s.replace(at, below(std::min<std::size_t>(n - at, 8) + 1), t[below(t.size())]);
        }
        break;
      }
    }
  }

  // A number written as text (digits, sign, dot, exponent) replaced by an interesting one.
  void replaceNumber(std::string& s) {
    std::vector<std::pair<std::size_t, std::size_t>> numbers;
    for (std::size_t i = 0; i < s.size();) {
      if (std::isdigit(static_cast<unsigned char>(s[i]))) {
        std::size_t b = i;
        if (b > 0 && (s[b - 1] == '-' || s[b - 1] == '+')) --b;
        while (i < s.size() &&
               (std::isdigit(static_cast<unsigned char>(s[i])) || s[i] == '.' || s[i] == 'e' || s[i] == 'E' ||
                ((s[i] == '-' || s[i] == '+') && (s[i - 1] == 'e' || s[i - 1] == 'E'))))
          ++i;
        numbers.emplace_back(b, i - b);
      } else {
        ++i;
      }
    }
    if (numbers.empty()) return;
    const auto [at, len] = numbers[below(numbers.size())];
    static const std::vector<std::string> nums = {"0",
                                                  "-1",
                                                  "1",
                                                  "2147483647",
                                                  "-2147483648",
                                                  "4294967296",
                                                  "9223372036854775808",
                                                  "18446744073709551615",
                                                  "1e309",
                                                  "-1e309",
                                                  "nan",
                                                  "inf",
                                                  "-inf",
                                                  "1e300",
                                                  "65536",
                                                  "100000",
                                                  "3",
                                                  "1.5",
                                                  "-0.0",
                                                  "99999999999999999999"};
    s.replace(at, len, nums[below(nums.size())]);
  }

  std::mt19937_64 rng_;
};

// ------------------------------------------------------------------------------------------------- running
struct Options {
  std::string target;
  double seconds = 10;
  std::uint64_t seed = 1;
  std::vector<fs::path> corpus;
  fs::path regressions;
  fs::path out = fs::temp_directory_path() / "endodepth-fuzz-findings";
  std::size_t max_len = 8192;
  unsigned timeout_s = 10;
  std::vector<fs::path> replay;
  fs::path write_seeds;  // write the generated seeds there (a libFuzzer corpus) and stop
};

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(stderr, "endodepth_fuzz: %s\n", why.c_str());
  std::fprintf(stderr,
               "usage: endodepth_fuzz --target NAME [--seconds S] [--seed N] [--corpus DIR]... "
               "[--regressions DIR] [--out DIR] [--max-len BYTES] [--max-alloc-mb MB] [--timeout S] "
               "[--write-seeds DIR] [--replay FILE...]\ntargets:");
  for (const auto& t : endodepth::fuzz::targets()) std::fprintf(stderr, " %s", t.name);
  std::fprintf(stderr, "\n");
  std::exit(2);
}

std::string readBytes(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

std::vector<fs::path> filesIn(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.is_regular_file() && e.path().filename().string()[0] != '.') out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

// A rejection message without its numbers and its scratch path, so that "size 3x4" and "size 5x6" are one class.
std::string messageClass(const std::string& m) {
  std::string out;
  const auto colon = m.find(": ");
  for (std::size_t i = colon == std::string::npos ? 0 : colon; i < m.size() && out.size() < 80; ++i) {
    if (std::isdigit(static_cast<unsigned char>(m[i]))) {
      if (out.empty() || out.back() != '#') out.push_back('#');
    } else {
      out.push_back(m[i]);
    }
  }
  return out;
}

enum class Outcome { kAccepted, kRejected };

// Runs one input; a finding other than a crash is reported here and ends the process.
Outcome runOne(const endodepth::fuzz::Target& t, const std::string& input, const Options& o,
               std::string* message) {
  g_input = &input;
  writeInput();
  ::alarm(o.timeout_s);
  g_in_parser = 1;
  std::string finding;
  Outcome result = Outcome::kAccepted;
  try {
    t.run(reinterpret_cast<const std::uint8_t*>(input.data()), input.size());
  } catch (const std::exception& e) {
    finding = std::string("an exception that is not endodepth::Error escaped (") + typeid(e).name() +
              "): " + e.what();
  } catch (...) {
    finding = "an exception of unknown type escaped";
  }
  g_in_parser = 0;
  ::alarm(0);
  if (!finding.empty()) {
    dumpInput(finding.c_str());
    std::exit(1);
  }
  const std::string& rejected = endodepth::fuzz::lastRejection();
  if (!rejected.empty()) {
    result = Outcome::kRejected;
    if (message != nullptr) *message = rejected;
  }
  return result;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage(a + " needs a value");
      return argv[++i];
    };
    if (a == "--target") {
      o.target = value();
    } else if (a == "--seconds") {
      o.seconds = std::stod(value());
    } else if (a == "--seed") {
      o.seed = std::stoull(value());
    } else if (a == "--corpus") {
      o.corpus.emplace_back(value());
    } else if (a == "--regressions") {
      o.regressions = value();
    } else if (a == "--out") {
      o.out = value();
    } else if (a == "--max-len") {
      o.max_len = std::stoull(value());
    } else if (a == "--max-alloc-mb") {
#ifndef ENDODEPTH_FUZZ_ASAN
      g_max_alloc = std::stoull(value()) << 20;
#else
      value();
      std::fprintf(stderr, "endodepth_fuzz: with ASan set ASAN_OPTIONS=max_allocation_size_mb=N instead\n");
#endif
    } else if (a == "--timeout") {
      o.timeout_s = static_cast<unsigned>(std::stoul(value()));
    } else if (a == "--write-seeds") {
      o.write_seeds = value();
    } else if (a == "--replay") {
      while (i + 1 < argc && std::strncmp(argv[i + 1], "--", 2) != 0) o.replay.emplace_back(argv[++i]);
    } else {
      usage("unknown argument " + a);
    }
  }
  if (o.target.empty()) usage("--target is required");
  const endodepth::fuzz::Target* t = endodepth::fuzz::findTarget(o.target);
  if (t == nullptr) usage("unknown target " + o.target);
  if (!o.write_seeds.empty()) {
    std::error_code mk;
    fs::create_directories(o.write_seeds, mk);
    std::size_t k = 0;
    for (const auto& s : t->seeds()) {
      std::ofstream(o.write_seeds / ("seed-" + std::to_string(k++)), std::ios::binary) << s;
    }
    std::printf("fuzz %s: %zu seeds written to %s\n", o.target.c_str(), k, o.write_seeds.c_str());
    return 0;
  }
#ifdef ENDODEPTH_FUZZ_REGRESSIONS_DIR
  if (o.regressions.empty()) o.regressions = fs::path(ENDODEPTH_FUZZ_REGRESSIONS_DIR) / o.target;
#endif

  std::error_code ec;
  fs::create_directories(o.out, ec);
  const fs::path crash = fs::absolute(o.out) / ("finding-" + o.target + "-seed" + std::to_string(o.seed) +
                                                "-pid" + std::to_string(::getpid()) + ".bin");
  std::snprintf(g_crash_path, sizeof g_crash_path, "%s", crash.c_str());
  std::printf("fuzz %s: a crash leaves its input in %s\n", o.target.c_str(), g_crash_path);
  std::fflush(stdout);
  // On an alternate stack, so that a stack overflow is reported too. With ASan its own handler reports SEGV, BUS
  // and FPE (and the death callback prints the path).
  static std::vector<char> alt_stack(1 << 16);
  stack_t ss{};
  ss.ss_sp = alt_stack.data();
  ss.ss_size = alt_stack.size();
  ::sigaltstack(&ss, nullptr);
  struct sigaction sa {};
  sa.sa_handler = onSignal;
  sa.sa_flags = SA_ONSTACK;
#ifdef ENDODEPTH_FUZZ_ASAN
  for (int sig : {SIGABRT, SIGALRM}) ::sigaction(sig, &sa, nullptr);
  __sanitizer_set_death_callback(onSanitizerDeath);
#else
  for (int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGALRM}) ::sigaction(sig, &sa, nullptr);
#endif

  // 1. Replays: --replay files, else the regression folder.
  const std::vector<fs::path> replays = o.replay.empty() ? filesIn(o.regressions) : o.replay;
  for (const auto& p : replays) {
    const std::string bytes = readBytes(p);
    std::string message;
    const Outcome r = runOne(*t, bytes, o, &message);
    if (!o.replay.empty()) {
      std::printf("%s: %s%s\n", p.c_str(),
                  r == Outcome::kAccepted ? "accepted" : "rejected: ", message.c_str());
    }
  }
  std::printf("fuzz %s: replayed %zu inputs from %s\n", o.target.c_str(), replays.size(),
              o.replay.empty() ? o.regressions.c_str() : "--replay");
  if (!o.replay.empty()) {
    std::remove(g_crash_path);
    return 0;
  }

  // 2. The mutation loop.
  std::vector<std::string> pool = t->seeds();
  for (const auto& dir : o.corpus) {
    for (const auto& p : filesIn(dir)) pool.push_back(readBytes(p));
  }
  const std::size_t seeds = pool.size();
  Mutator m(o.seed);
  std::set<std::string> messages;
  std::size_t iterations = 0, accepted = 0;
  const auto start = std::chrono::steady_clock::now();
  auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };
  for (const auto& s : pool) runOne(*t, s, o, nullptr);  // the seeds themselves
  while (elapsed() < o.seconds) {
    const std::string input = m.mutate(pool[m.below(pool.size())], pool, o.max_len);
    std::string message;
    const Outcome r = runOne(*t, input, o, &message);
    ++iterations;
    if (r == Outcome::kAccepted) {
      ++accepted;
      if (pool.size() < 512 && m.below(8) == 0) pool.push_back(input);
    } else if (messages.size() < 4096 && messages.insert(messageClass(message)).second && pool.size() < 512) {
      pool.push_back(input);  // a rejection not seen before: probably a new path through the parser
    }
  }
  std::printf(
      "fuzz %s: %zu iterations in %.1f s (seed %llu), %zu seeds, pool %zu, %zu accepted, 0 findings\n",
      o.target.c_str(), iterations, elapsed(), static_cast<unsigned long long>(o.seed), seeds, pool.size(),
      accepted);
  std::printf("fuzz %s: %zu distinct rejection messages\n", o.target.c_str(), messages.size());
  std::remove(g_crash_path);
  return 0;
}

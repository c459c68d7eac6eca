// Linked into every test executable (tests/CMakeLists.txt): after its tests, the guard zones of the global
// context's pool (ENDODEPTH_POOL_GUARD=1, runtime/buffer_pool.h) are checked while the device is still whole, and
// an overwritten guard fails the run.
#include <gtest/gtest.h>

#include "runtime/context.h"
#include "runtime/error.h"

namespace endodepth::testing {
namespace {

class PoolGuardCheck : public ::testing::Environment {
 public:
  void TearDown() override {
    if (!Context::created()) return;
    Context& ctx = Context::global();
    ctx.finish();  // nothing is left running at exit
    try {
      ctx.pool()->checkGuards();
    } catch (const Error& e) {
      ADD_FAILURE() << e.what();
    }
  }
};

[[maybe_unused]] ::testing::Environment* const kPoolGuardCheck =
    ::testing::AddGlobalTestEnvironment(new PoolGuardCheck);

}  // namespace
}  // namespace endodepth::testing

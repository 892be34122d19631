// How many fits fit-batch and fit-sequence run at once (core/concurrent_jobs.h).
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cstdint>

#include "tsplinemm/core/concurrent_jobs.h"

namespace {

using namespace tsplinemm;

TEST(ConcurrentJobs, ARequestIsKeptButNeverAboveTheTasks) {
  EXPECT_EQ(concurrent_jobs(3, 10, 1), 3);
  EXPECT_EQ(concurrent_jobs(8, 2, 1), 2);
  EXPECT_EQ(concurrent_jobs(5, 0, 1), 1);  // an empty list still runs one worker
  // A request is the user's: memory does not lower it.
  EXPECT_EQ(concurrent_jobs(2, 4, ~std::uint64_t{0}), 2);
}

TEST(ConcurrentJobs, AutomaticIsOnePerCoreAndNoMoreThanTheTasks) {
  EXPECT_EQ(concurrent_jobs(0, 1000, 1, 3), 3);
  EXPECT_EQ(concurrent_jobs(0, 2, 1, 3), 2);
  EXPECT_EQ(concurrent_jobs(0, 1, 1, 3), 1);
  EXPECT_EQ(concurrent_jobs(0, 5, 1, 0), 1);  // never none
}

TEST(ConcurrentJobs, TheCoresAreOpenMPsThreadCount) {
  // OMP_NUM_THREADS (here: the calling thread's count) limits the cores fits share.
  const int before = omp_get_max_threads();
  EXPECT_EQ(fit_cores(), before);
  EXPECT_EQ(concurrent_jobs(0, 1000, 1), before);
  omp_set_num_threads(1);
  EXPECT_EQ(fit_cores(), 1);
  EXPECT_EQ(concurrent_jobs(0, 1000, 1), 1);
  omp_set_num_threads(before);
}

TEST(ConcurrentJobs, AutomaticIsBoundByHalfTheAvailableMemory) {
  const std::uint64_t available = available_memory_bytes();
  ASSERT_GT(available, 0u) << "/proc/meminfo has no MemAvailable";
  // Tasks larger than half the memory: one at a time, never none.
  EXPECT_EQ(concurrent_jobs(0, 1000, available), 1);
  EXPECT_EQ(concurrent_jobs(0, 1000, ~std::uint64_t{0}), 1);
  // Tasks just over a sixth of the memory: two fit in half of it.
  EXPECT_EQ(concurrent_jobs(0, 1000, available / 6 + 1, 8), 2);
}

TEST(ConcurrentJobs, AFitsMemoryGrowsWithItsPointsUpToTheThinningLimit) {
  EXPECT_LT(fit_memory_bytes(0), fit_memory_bytes(100000));
  EXPECT_EQ(fit_memory_bytes(1000000), fit_memory_bytes(50000000));  // thinned to 1,000,000
  EXPECT_GT(fit_memory_bytes(1000000), std::uint64_t{1} << 30);      // ~1 GB for a dense scan
}

}  // namespace

#pragma once
// How many fits to run at once. One fit keeps about 1.5 cores busy however many it is given (its
// serial stages, the waits between parallel ones), so a list of scans or frames goes fastest as
// one fit per core, each on one thread (docs/batches.md measures it). The memory each fit holds
// bounds how many can run.
#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <fstream>
#include <string>

namespace tsplinemm {

/// What a fit holds beyond the model's set-up: about 64 MB of per-fit matrices plus 1 KB per
/// scan point (the scan's KD-tree, normals, correspondences; 0.68 KB measured at 925,000
/// points), for scans of up to `points` points (more are thinned to 1,000,000).
inline std::uint64_t fit_memory_bytes(std::uint64_t points) {
  return (std::uint64_t{64} << 20) + std::min<std::uint64_t>(points, 1000000) * 1024;
}

/// Memory the system can give new work without swapping (Linux: MemAvailable); 0 when unknown.
inline std::uint64_t available_memory_bytes() {
  std::ifstream meminfo("/proc/meminfo");
  std::string key;
  std::uint64_t kilobytes = 0;
  while (meminfo >> key >> kilobytes) {
    if (key == "MemAvailable:") return kilobytes * 1024;
    meminfo.ignore(256, '\n');
  }
  return 0;
}

/// The cores fits run at once may share: OpenMP's thread count for the calling thread
/// (OMP_NUM_THREADS when set, else every core this process may run on).
inline int fit_cores() {
  return std::max(1, omp_get_max_threads());
}

/// `requested` (clamped to [1, tasks]) when it is 1 or more; for 0, automatic: one per core of
/// `cores`, no more than `tasks`, and no more than fit in half the available memory at
/// `task_bytes` each. At least 1.
inline int concurrent_jobs(int requested, int tasks, std::uint64_t task_bytes,
                           int cores = fit_cores()) {
  tasks = std::max(tasks, 1);
  if (requested >= 1) return std::min(requested, tasks);
  int jobs = std::min(std::max(cores, 1), tasks);
  const std::uint64_t available = available_memory_bytes();
  if (available > 0 && task_bytes > 0)
    jobs = static_cast<int>(
        std::min<std::uint64_t>(static_cast<std::uint64_t>(jobs), available / 2 / task_bytes));
  return std::max(jobs, 1);
}

}  // namespace tsplinemm

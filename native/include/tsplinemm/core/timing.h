#pragma once
// Wall-clock timing of the stages that reports and benchmarks give in milliseconds.
#include <chrono>

namespace tsplinemm {

using Clock = std::chrono::steady_clock;

/// Milliseconds since `start` (steady clock).
inline double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

/// Seconds since `start`.
inline double seconds_since(Clock::time_point start) {
  return ms_since(start) / 1000;
}

}  // namespace tsplinemm

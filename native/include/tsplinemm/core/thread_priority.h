#pragma once
// Scheduling priority of the calling thread.
#ifdef __linux__
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cerrno>
#endif

namespace tsplinemm {

/// Lowers the calling thread's priority to `nice` (Linux: the thread's own nice value, which the
/// threads it starts inherit; elsewhere nothing), so work needed only later runs on the cores
/// the urgent work leaves idle instead of taking turns with it. Never raises a priority; best
/// effort (a refusal changes nothing).
inline void lower_thread_priority(int nice) {
#ifdef __linux__
  const auto thread = static_cast<id_t>(syscall(SYS_gettid));
  errno = 0;
  const int now = getpriority(PRIO_PROCESS, thread);
  if (errno == 0 && now < nice) setpriority(PRIO_PROCESS, thread, nice);
#else
  (void)nice;
#endif
}

}  // namespace tsplinemm

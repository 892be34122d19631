#pragma once
// Order statistics by std::nth_element (linear time, no full sort). Each picks one element of
// the values, never an average of two, so results are exact values of the input.
#include <algorithm>
#include <cstddef>
#include <vector>

namespace tsplinemm {

/// The element that would sit at position k (0-based) if `values` were sorted; reorders
/// `values`. Needs k < values.size().
inline double nth_value(std::vector<double>& values, size_t k) {
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k), values.end());
  return values[k];
}

/// The upper median values[n / 2] of the sorted values; reorders `values`. Needs a non-empty
/// `values`.
inline double median(std::vector<double>& values) {
  return nth_value(values, values.size() / 2);
}

/// The value at fraction q (0..1) of the sorted values, nearest rank (position
/// round(q (n - 1)), at most n - 1), on a copy; 0 for no values.
inline double quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0;
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * (values.size() - 1) + 0.5));
  return nth_value(values, k);
}

}  // namespace tsplinemm

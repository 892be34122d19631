#pragma once
// The lower triangle of a symmetric n x n matrix stored column by column in one column
// (a(j, j), ..., a(n-1, j) for j = 0, 1, ...): half the memory of the full matrix, and the
// layout the model file stores Algorithm 1's Gram matrices in (model::StoredOperators).
#include <Eigen/Core>
#include <memory>
#include <utility>

namespace tsplinemm::fit {

/// n (n + 1) / 2.
inline Eigen::Index packed_size(Eigen::Index n) {
  return n * (n + 1) / 2;
}

/// A packed lower triangle, owned or read in place: a one-shot fit reads the model file's stored
/// Gram matrices where the file is mapped (`keep` holds the mapping) instead of copying them.
class PackedLower {
 public:
  PackedLower() = default;
  PackedLower(Eigen::VectorXd owned) : owned_(std::move(owned)) {}  // NOLINT: a computed one
  /// `size` values at `data`, which `keep` keeps alive.
  PackedLower(const double* data, Eigen::Index size, std::shared_ptr<const void> keep)
      : data_(data), size_(size), keep_(std::move(keep)) {}

  Eigen::Map<const Eigen::VectorXd> values() const {
    return data_ ? Eigen::Map<const Eigen::VectorXd>(data_, size_)
                 : Eigen::Map<const Eigen::VectorXd>(owned_.data(), owned_.size());
  }
  Eigen::Index size() const { return data_ ? size_ : owned_.size(); }
  /// Whether the values are read in place (not a copy).
  bool in_place() const { return data_ != nullptr; }
  friend bool operator==(const PackedLower& a, const PackedLower& b) {
    return a.size() == b.size() && a.values() == b.values();
  }
  friend bool operator!=(const PackedLower& a, const PackedLower& b) { return !(a == b); }

 private:
  Eigen::VectorXd owned_;
  const double* data_ = nullptr;
  Eigen::Index size_ = 0;
  std::shared_ptr<const void> keep_;
};

/// The lower triangle of a square matrix (the upper is not read).
Eigen::VectorXd packed_lower(const Eigen::MatrixXd& a);

/// The n x n matrix of a packed lower triangle (zero above the diagonal); empty when `packed`
/// is not one column of packed_size(n) entries.
Eigen::MatrixXd unpacked_lower(const Eigen::Ref<const Eigen::MatrixXd>& packed, Eigen::Index n);

/// The lower triangle of `a` (n x n, resized when it is not) set to scale · packed (+ added, a
/// second packed triangle of the same size, when not null), entry by entry; the upper part is
/// left as it is.
void assign_packed_lower(const PackedLower& packed, double scale, const PackedLower* added,
                         Eigen::Index n, Eigen::MatrixXd& a);

}  // namespace tsplinemm::fit

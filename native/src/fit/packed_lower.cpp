#include "tsplinemm/fit/packed_lower.h"

namespace tsplinemm::fit {

Eigen::VectorXd packed_lower(const Eigen::MatrixXd& a) {
  const Eigen::Index n = a.rows();
  Eigen::VectorXd out(packed_size(n));
  for (Eigen::Index j = 0, at = 0; j < n; at += n - j, ++j)
    out.segment(at, n - j) = a.col(j).tail(n - j);
  return out;
}

Eigen::MatrixXd unpacked_lower(const Eigen::Ref<const Eigen::MatrixXd>& packed, Eigen::Index n) {
  if (packed.cols() != 1 || packed.rows() != packed_size(n)) return {};
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(n, n);
  for (Eigen::Index j = 0, at = 0; j < n; at += n - j, ++j)
    a.col(j).tail(n - j) = packed.col(0).segment(at, n - j);
  return a;
}

void assign_packed_lower(const PackedLower& packed, double scale, const PackedLower* added,
                         Eigen::Index n, Eigen::MatrixXd& a) {
  if (a.rows() != n || a.cols() != n) a.resize(n, n);
  const auto p = packed.values();
  for (Eigen::Index j = 0, at = 0; j < n; at += n - j, ++j) {
    if (added)
      a.col(j).tail(n - j) = scale * p.segment(at, n - j) + added->values().segment(at, n - j);
    else
      a.col(j).tail(n - j) = scale * p.segment(at, n - j);
  }
}

}  // namespace tsplinemm::fit

#pragma once
// Dense Cholesky factorisation of Algorithm 1's normal matrix (9 (N_id + N_ex) unknowns, 1,377
// for the default model) on every core. Eigen's LLT runs its trailing rank updates (nearly all
// of the work) on one thread; here they are split into tiles that the cores update at once.
#include <Eigen/Core>

namespace tsplinemm::geometry {

/// A = L Lᵀ in place: the lower triangle of `a` becomes L, the strict upper triangle is left as
/// it was (as Eigen::LLT<Ref<MatrixXd>, Lower>).
/// @param a     n x n symmetric positive definite matrix; only its lower triangle is read
/// @param block panel and tile width
/// @return false when `a` is not (numerically) positive definite
bool llt_in_place(Eigen::Ref<Eigen::MatrixXd> a, int block = 128);

}  // namespace tsplinemm::geometry

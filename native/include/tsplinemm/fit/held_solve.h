#pragma once
// A dense SPD system A x = b factorised once (A = L Lᵀ), solved as it is and with some unknowns
// held at 0: x = x₀ - A⁻¹ E_h (E_hᵀ A⁻¹ E_h)⁻¹ E_hᵀ x₀ (E_h the held unknowns' unit vectors).
// E_hᵀ A⁻¹ E_h is read from M = Eᵀ A⁻¹ E over every blend-shape weight's unknown (E their unit
// vectors; M = YᵀY with Y = L⁻¹E), made once per factor, so a pass costs one h x h solve and
// one solve through the factor. Blend-shape weights held >= 0 by it (Algorithm 1's identity
// separation, the sequence fit's expressions).
#include <Eigen/Core>
#include <memory>
#include <vector>

namespace tsplinemm::fit {

/// Where the blend-shape weights sit in the unknowns: per group (shape unit) `modes` unknowns,
/// the expressions at [first, first + count).
struct ExpressionLayout {
  int groups = 0, modes = 0, first = 0, count = 0;
  /// An expression whose weight (mean over the groups) is below this is held at 0 in every
  /// group too (0: only negative weights are held).
  double min_weight = 0.0;
};

class HeldSolver {
 public:
  /// The matrix to factorise: fill its lower triangle, then factorise().
  Eigen::MatrixXd& matrix() {
    adopted_.reset();
    return factor_;
  }
  /// L, in the lower triangle (factorise()'s or the adopted one).
  const Eigen::MatrixXd& factor() const { return adopted_ ? *adopted_ : factor_; }
  /// A = L Lᵀ in place (both cores); false when A is not positive definite. Forgets the kept
  /// columns of the previous factor.
  bool factorise();
  Eigen::VectorXd solve(const Eigen::VectorXd& b) const;     ///< A⁻¹ b
  Eigen::VectorXd multiply(const Eigen::VectorXd& v) const;  ///< A v = L (Lᵀ v)
  /// x₀ = A⁻¹ b re-solved with every negative weight of `layout` held at 0 (then those below
  /// layout.min_weight), until none is left: at most 16 passes.
  Eigen::VectorXd hold_expressions(const Eigen::VectorXd& x0, const ExpressionLayout& layout);

  /// M = Eᵀ A⁻¹ E of `layout`'s weights (group-major: group g's weight e at g · count + e),
  /// made now if it is not yet.
  const Eigen::MatrixXd& held_inverse(const ExpressionLayout& layout);
  /// Shares a factor made before (`factor`: L in the lower triangle, as factorise() leaves it;
  /// not copied) and takes, when not empty, its held_inverse() for the layout
  /// hold_expressions() will be given.
  void adopt(std::shared_ptr<const Eigen::MatrixXd> factor, Eigen::MatrixXd held_inverse);

 private:
  Eigen::MatrixXd factor_;  // L in the lower triangle (when nothing is adopted)
  std::shared_ptr<const Eigen::MatrixXd> adopted_;
  Eigen::MatrixXd held_inverse_;  // M (both triangles), or empty: not made yet
};

}  // namespace tsplinemm::fit

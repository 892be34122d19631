#include "tsplinemm/model/shape_units.h"

#include <algorithm>
#include <cmath>

#include "tsplinemm/core/error.h"
#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::model {
namespace {

double mean_of(const Eigen::MatrixX2d& l, int first, int last, int axis) {
  double sum = 0;
  for (int i = first; i <= last; ++i) sum += l(i, axis);
  return sum / (last - first + 1);
}
double max_of(const Eigen::MatrixX2d& l, int first, int last, int axis) {
  return l.block(first, axis, last - first + 1, 1).maxCoeff();
}
double min_of(const Eigen::MatrixX2d& l, int first, int last, int axis) {
  return l.block(first, axis, last - first + 1, 1).minCoeff();
}

// Even-odd rule point-in-polygon.
bool inside_polygon(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& poly) {
  bool inside = false;
  for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const Eigen::Vector2d &a = poly[i], &b = poly[j];
    if ((a.y() > p.y()) != (b.y() > p.y()) &&
        p.x() < (b.x() - a.x()) * (p.y() - a.y()) / (b.y() - a.y()) + a.x())
      inside = !inside;
  }
  return inside;
}

}  // namespace

int shape_unit_at(const Eigen::Vector2d& u, const Eigen::MatrixX2d& l) {
  if (l.rows() != 68) throw Error("shape units need the 68 iBUG landmarks");
  const double x = u.x(), y = u.y();
  const double centre_x = 0.5 * (mean_of(l, 36, 41, 0) + mean_of(l, 42, 47, 0));
  const double eye_y = mean_of(l, 36, 47, 1);
  const double lower_lid_y = std::min(min_of(l, 40, 41, 1), min_of(l, 46, 47, 1));
  const double brow_top_y = max_of(l, 17, 26, 1);
  const double inner_brow_y = 0.5 * (l(21, 1) + l(22, 1));
  const double nose_bottom_y = l(33, 1);
  const double eye_to_nose = eye_y - nose_bottom_y;  // the face's vertical scale
  const double side = (x < centre_x) ? 0 : 1;        // 0 = subject's right (iBUG 36 side)

  // Face contour: the jaw line, closed by a cap above the forehead between its upper ends.
  std::vector<Eigen::Vector2d> contour;
  for (int i = 0; i <= 16; ++i) contour.push_back(l.row(i).transpose());
  const double cap_y = brow_top_y + 1.2 * eye_to_nose;
  contour.push_back({l(16, 0), cap_y});
  contour.push_back({l(0, 0), cap_y});
  if (!inside_polygon(u, contour)) return kG;

  // Mouth: ellipse around the outer lip line.
  const Eigen::Vector2d mouth_centre(mean_of(l, 48, 59, 0), mean_of(l, 48, 59, 1));
  const double mouth_half_width = 0.5 * std::abs(l(54, 0) - l(48, 0));
  const double mouth_half_height = 0.5 * (max_of(l, 48, 59, 1) - min_of(l, 48, 59, 1));
  const double ex = (x - mouth_centre.x()) / (1.2 * mouth_half_width);
  const double ey = (y - mouth_centre.y()) / (1.35 * mouth_half_height + 0.1 * mouth_half_width);
  if (ex * ex + ey * ey <= 1) return kE;

  // Chin below the lips, between the widened mouth corners.
  if (y < mouth_centre.y() && std::abs(x - mouth_centre.x()) < 1.4 * mouth_half_width) return kF;

  // Nose from below the nostrils to the inner brows.
  const double nose_half_width = 0.5 * std::abs(l(35, 0) - l(31, 0));
  if (std::abs(x - centre_x) < 1.4 * nose_half_width && y > nose_bottom_y - 0.1 * eye_to_nose &&
      y < inner_brow_y)
    return kC;

  // Eye and brow band.
  const double band_low = lower_lid_y - 0.35 * (lower_lid_y - nose_bottom_y);
  const double band_high = brow_top_y + 0.2 * eye_to_nose;
  if (y >= band_low && y <= band_high) return side == 0 ? kB1 : kB2;
  if (y > band_high) return kA;
  return side == 0 ? kD1 : kD2;
}

Eigen::VectorXi assign_shape_units(const spline::TMesh& tmesh,
                                   const Eigen::MatrixX2d& landmarks68) {
  Eigen::VectorXi units(tmesh.control_points());
  for (int i = 0; i < tmesh.control_points(); ++i)
    units(i) = shape_unit_at(tmesh.knots.row(i).transpose(), landmarks68);
  return units;
}

}  // namespace tsplinemm::model

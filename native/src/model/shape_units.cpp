#include "tsplinemm/model/shape_units.h"

#include <algorithm>
#include <cmath>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/ibug.h"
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
  if (l.rows() != ibug::kCount) throw Error("shape units need the 68 iBUG landmarks");
  const double x = u.x(), y = u.y();
  const double centre_x = 0.5 * (mean_of(l, ibug::kRightEyeFirst, ibug::kRightEyeLast, 0) +
                                 mean_of(l, ibug::kLeftEyeFirst, ibug::kLeftEyeLast, 0));
  const double eye_y = mean_of(l, ibug::kRightEyeFirst, ibug::kLeftEyeLast, 1);
  const double lower_lid_y =
      std::min(min_of(l, ibug::kRightLowerLidFirst, ibug::kRightLowerLidLast, 1),
               min_of(l, ibug::kLeftLowerLidFirst, ibug::kLeftLowerLidLast, 1));
  const double brow_top_y = max_of(l, ibug::kRightBrowFirst, ibug::kLeftBrowLast, 1);
  const double inner_brow_y = 0.5 * (l(ibug::kRightBrowInner, 1) + l(ibug::kLeftBrowInner, 1));
  const double nose_bottom_y = l(ibug::kNoseBottom, 1);
  const double eye_to_nose = eye_y - nose_bottom_y;  // the face's vertical scale
  const double side = (x < centre_x) ? 0 : 1;        // 0 = subject's right (iBUG 36 side)

  // Face contour: the jaw line, closed by a cap above the forehead between its upper ends.
  std::vector<Eigen::Vector2d> contour;
  for (int i = ibug::kJawFirst; i <= ibug::kJawLast; ++i) contour.push_back(l.row(i).transpose());
  const double cap_y = brow_top_y + 1.2 * eye_to_nose;
  contour.push_back({l(ibug::kJawLast, 0), cap_y});
  contour.push_back({l(ibug::kJawFirst, 0), cap_y});
  if (!inside_polygon(u, contour)) return kG;

  // Mouth: ellipse around the outer lip line.
  const Eigen::Vector2d mouth_centre(mean_of(l, ibug::kOuterLipFirst, ibug::kOuterLipLast, 0),
                                     mean_of(l, ibug::kOuterLipFirst, ibug::kOuterLipLast, 1));
  const double mouth_half_width = 0.5 * std::abs(l(ibug::kMouthLeft, 0) - l(ibug::kMouthRight, 0));
  const double mouth_half_height = 0.5 * (max_of(l, ibug::kOuterLipFirst, ibug::kOuterLipLast, 1) -
                                          min_of(l, ibug::kOuterLipFirst, ibug::kOuterLipLast, 1));
  const double ex = (x - mouth_centre.x()) / (1.2 * mouth_half_width);
  const double ey = (y - mouth_centre.y()) / (1.35 * mouth_half_height + 0.1 * mouth_half_width);
  if (ex * ex + ey * ey <= 1) return kE;

  // Chin below the lips, between the widened mouth corners.
  if (y < mouth_centre.y() && std::abs(x - mouth_centre.x()) < 1.4 * mouth_half_width) return kF;

  // Nose from below the nostrils to the inner brows.
  const double nose_half_width =
      0.5 * std::abs(l(ibug::kLeftNostril, 0) - l(ibug::kRightNostril, 0));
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

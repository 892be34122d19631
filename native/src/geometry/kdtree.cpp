#include "tsplinemm/geometry/kdtree.h"

#include <cmath>
#include <cstdint>
#include <limits>
#include <nanoflann.hpp>
#include <string>

#include "tsplinemm/core/error.h"

namespace tsplinemm::geometry {
namespace {

// Below this many queries a batch runs on the calling thread: the OpenMP fork costs more.
constexpr Eigen::Index kParallelMinQueries = 512;

// nanoflann dataset adaptor over the row-major copy.
struct RowPointsAdaptor {
  const RowPoints* points = nullptr;
  size_t kdtree_get_point_count() const { return static_cast<size_t>(points->rows()); }
  double kdtree_get_pt(uint32_t index, size_t dim) const { return (*points)(index, dim); }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<
    nanoflann::L2_Simple_Adaptor<double, RowPointsAdaptor, double, uint32_t>, RowPointsAdaptor, 3,
    uint32_t>;

void check_queries(const Eigen::MatrixX3d& queries, const char* caller) {
  if (!queries.allFinite()) {
    for (Eigen::Index i = 0; i < queries.rows(); ++i) {
      if (!queries.row(i).allFinite())
        throw Error(std::string(caller) + ": query point " + std::to_string(i) +
                    " has a non-finite coordinate");
    }
  }
}

}  // namespace

struct PointCloudIndex::Impl {
  RowPoints points;
  RowPointsAdaptor adaptor;
  Tree tree;
  Impl(const Eigen::MatrixX3d& input, int leaf_size)
      : points(input),
        adaptor{&points},
        tree(3, adaptor,
             nanoflann::KDTreeSingleIndexAdaptorParams(static_cast<size_t>(leaf_size))) {}
};

PointCloudIndex::PointCloudIndex(const Eigen::MatrixX3d& points, int leaf_size) {
  if (points.rows() == 0) throw Error("PointCloudIndex: no points given; pass an N x 3 array");
  if (points.rows() >= std::numeric_limits<int>::max())
    throw Error("PointCloudIndex: too many points (" + std::to_string(points.rows()) +
                "); at most 2^31 - 2 are supported");
  if (leaf_size < 1 || leaf_size > 1000)
    throw Error("PointCloudIndex: leaf_size must be in 1..1000, got " + std::to_string(leaf_size));
  if (!points.allFinite()) {
    for (Eigen::Index i = 0; i < points.rows(); ++i) {
      if (!points.row(i).allFinite())
        throw Error("PointCloudIndex: point " + std::to_string(i) +
                    " has a non-finite coordinate (NaN or infinity); remove it first");
    }
  }
  impl_ = std::make_unique<Impl>(points, leaf_size);
}

PointCloudIndex::~PointCloudIndex() = default;
PointCloudIndex::PointCloudIndex(PointCloudIndex&& other) noexcept = default;
PointCloudIndex& PointCloudIndex::operator=(PointCloudIndex&& other) noexcept = default;

int PointCloudIndex::size() const {
  return static_cast<int>(impl_->points.rows());
}

const RowPoints& PointCloudIndex::points() const {
  return impl_->points;
}

Eigen::Vector3d PointCloudIndex::point(int i) const {
  return impl_->points.row(i).transpose();
}

int PointCloudIndex::nearest(const Eigen::Vector3d& query, double* squared_distance) const {
  if (!query.allFinite()) throw Error("PointCloudIndex::nearest: the query is not finite");
  uint32_t index = 0;
  double distance = 0;
  nanoflann::KNNResultSet<double, uint32_t> result(1);
  result.init(&index, &distance);
  impl_->tree.findNeighbors(result, query.data(), nanoflann::SearchParams());
  if (squared_distance) *squared_distance = distance;
  return static_cast<int>(index);
}

NearestNeighbors PointCloudIndex::nearest(const Eigen::MatrixX3d& queries) const {
  NearestNeighbors out;
  nearest_into(queries, out.indices, out.squared_distances, true);
  return out;
}

void PointCloudIndex::nearest_into(const Eigen::MatrixX3d& queries, Eigen::VectorXi& indices,
                                   Eigen::VectorXd& squared_distances, bool parallel,
                                   bool hinted) const {
  check_queries(queries, "PointCloudIndex::nearest");
  const Eigen::Index m = queries.rows();
  if (hinted &&
      (indices.size() != m || (m && (indices.minCoeff() < 0 || indices.maxCoeff() >= size()))))
    throw Error("PointCloudIndex::nearest: the hints are not one index per query");
  indices.resize(m);
  squared_distances.resize(m);
  const Tree& tree = impl_->tree;
  const RowPoints& pts = impl_->points;
#pragma omp parallel for schedule(static) if (parallel && m >= kParallelMinQueries)
  for (Eigen::Index i = 0; i < m; ++i) {
    const double q[3] = {queries(i, 0), queries(i, 1), queries(i, 2)};
    uint32_t index = 0;
    double distance = 0;
    nanoflann::KNNResultSet<double, uint32_t> result(1);
    result.init(&index, &distance);
    if (hinted) {
      // The hint's own distance bounds the search (nanoflann prunes by the result's worst
      // distance and only accepts strictly nearer points).
      index = static_cast<uint32_t>(indices[i]);
      distance = 0;
      for (int c = 0; c < 3; ++c) distance += (q[c] - pts(index, c)) * (q[c] - pts(index, c));
    }
    tree.findNeighbors(result, q, nanoflann::SearchParams());
    indices[i] = static_cast<int>(index);
    squared_distances[i] = distance;
  }
}

KNearestNeighbors PointCloudIndex::k_nearest(const Eigen::MatrixX3d& queries, int k) const {
  if (k < 1) throw Error("PointCloudIndex::k_nearest: k must be >= 1, got " + std::to_string(k));
  check_queries(queries, "PointCloudIndex::k_nearest");
  const Eigen::Index m = queries.rows();
  const int found_max = std::min(k, size());
  KNearestNeighbors out;
  out.indices.setConstant(m, found_max, -1);
  out.squared_distances.setConstant(m, found_max, std::numeric_limits<double>::infinity());
  const Tree& tree = impl_->tree;
#pragma omp parallel if (m >= kParallelMinQueries)
  {
    std::vector<uint32_t> index(found_max);
    std::vector<double> distance(found_max);
#pragma omp for schedule(static)
    for (Eigen::Index i = 0; i < m; ++i) {
      const double q[3] = {queries(i, 0), queries(i, 1), queries(i, 2)};
      nanoflann::KNNResultSet<double, uint32_t> result(found_max);
      result.init(index.data(), distance.data());
      tree.findNeighbors(result, q, nanoflann::SearchParams());
      const int found = static_cast<int>(result.size());
      for (int j = 0; j < found; ++j) {
        out.indices(i, j) = static_cast<int>(index[j]);
        out.squared_distances(i, j) = distance[j];
      }
    }
  }
  return out;
}

std::vector<std::pair<int, double>> PointCloudIndex::nearest_k(const Eigen::Vector3d& query,
                                                               int k) const {
  if (k < 1) throw Error("PointCloudIndex::nearest_k: k must be >= 1, got " + std::to_string(k));
  if (!query.allFinite()) throw Error("PointCloudIndex::nearest_k: the query is not finite");
  const int found_max = std::min(k, size());
  std::vector<uint32_t> index(found_max);
  std::vector<double> distance(found_max);
  nanoflann::KNNResultSet<double, uint32_t> result(found_max);
  result.init(index.data(), distance.data());
  impl_->tree.findNeighbors(result, query.data(), nanoflann::SearchParams());
  std::vector<std::pair<int, double>> out(result.size());
  for (size_t j = 0; j < out.size(); ++j) out[j] = {static_cast<int>(index[j]), distance[j]};
  return out;
}

std::vector<std::pair<int, double>> PointCloudIndex::within_radius(const Eigen::Vector3d& center,
                                                                   double radius) const {
  if (!center.allFinite()) throw Error("PointCloudIndex::within_radius: the center is not finite");
  if (!(radius >= 0) || !std::isfinite(radius))
    throw Error("PointCloudIndex::within_radius: radius must be finite and >= 0");
  std::vector<std::pair<uint32_t, double>> matches;
  nanoflann::SearchParams params;
  params.sorted = true;
  // nanoflann compares squared distances against the "radius" argument.
  impl_->tree.radiusSearch(center.data(), radius * radius, matches, params);
  std::vector<std::pair<int, double>> out;
  out.reserve(matches.size());
  for (const auto& [index, distance] : matches) out.emplace_back(static_cast<int>(index), distance);
  return out;
}

}  // namespace tsplinemm::geometry

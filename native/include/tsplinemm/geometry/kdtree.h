#pragma once
// Closest-point queries over a fixed 3D point set: a nanoflann KD-tree (Blanco & Rai, nanoflann
// 1.4) over a private row-major copy of the points. Batch queries run in parallel (OpenMP); the
// index is immutable after construction, so concurrent queries from several threads are safe.
#include <Eigen/Core>
#include <memory>
#include <utility>
#include <vector>

namespace tsplinemm::geometry {

/// N x 3 row-major points, the layout the KD-tree reads.
using RowPoints = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

/// The nearest indexed point of each query point.
struct NearestNeighbors {
  Eigen::VectorXi indices;            ///< m indices into the indexed points (0-based)
  Eigen::VectorXd squared_distances;  ///< m squared Euclidean distances to those points
};

/// The k nearest indexed points of each query point, nearest first (k is capped at the number
/// of indexed points N).
struct KNearestNeighbors {
  Eigen::MatrixXi indices;            ///< m x min(k, N) indices
  Eigen::MatrixXd squared_distances;  ///< m x min(k, N) squared distances
};

/// KD-tree over a 3D point set (scan vertices, a point cloud, model samples).
class PointCloudIndex {
 public:
  /// Builds the tree (O(N log N), single-threaded).
  /// @param points    N x 3 finite positions, 1 <= N < 2^31; copied, so the caller's matrix may
  ///                  change or go away afterwards.
  /// @param leaf_size most points per tree leaf (nanoflann leaf_max_size), 1..1000; 10 by default
  ///                  (faster queries than larger leaves, slightly slower build).
  /// @throws tsplinemm::Error for no points, non-finite coordinates or a bad leaf size.
  explicit PointCloudIndex(const Eigen::MatrixX3d& points, int leaf_size = 10);
  ~PointCloudIndex();
  PointCloudIndex(PointCloudIndex&& other) noexcept;
  PointCloudIndex& operator=(PointCloudIndex&& other) noexcept;
  PointCloudIndex(const PointCloudIndex&) = delete;
  PointCloudIndex& operator=(const PointCloudIndex&) = delete;

  /// Number of indexed points N.
  int size() const;
  /// The indexed points (the private copy).
  const RowPoints& points() const;
  /// Indexed point i (unchecked).
  Eigen::Vector3d point(int i) const;

  /// Nearest indexed point of one query.
  /// @param query            a finite position.
  /// @param squared_distance receives the squared distance when not null.
  /// @return the index of the nearest point.
  int nearest(const Eigen::Vector3d& query, double* squared_distance = nullptr) const;

  /// Nearest indexed point of every row of `queries`, in parallel.
  /// @param queries m x 3 finite positions (m may be 0).
  /// @throws tsplinemm::Error for a non-finite query.
  NearestNeighbors nearest(const Eigen::MatrixX3d& queries) const;

  /// As nearest(queries), writing into caller storage (resized to m) so loops such as ICP
  /// reuse it.
  /// @param queries           m x 3 finite positions.
  /// @param indices           receives m indices.
  /// @param squared_distances receives m squared distances.
  /// @param parallel          false runs on the calling thread (e.g. inside another parallel
  ///                          loop); true uses OpenMP when m is large enough to pay off.
  /// @param hinted            true: `indices` already holds m valid indices of points near
  ///                          each query (an ICP loop's last pairs); the search starts with
  ///                          that point's distance as its bound, so it only visits cells where
  ///                          something nearer can be: the same answer, found faster.
  void nearest_into(const Eigen::MatrixX3d& queries, Eigen::VectorXi& indices,
                    Eigen::VectorXd& squared_distances, bool parallel = true,
                    bool hinted = false) const;

  /// The k nearest indexed points of every query, nearest first, in parallel.
  /// @param queries m x 3 finite positions.
  /// @param k       how many neighbours, >= 1 (more than N gives N columns).
  KNearestNeighbors k_nearest(const Eigen::MatrixX3d& queries, int k) const;

  /// The k nearest indexed points of one query, nearest first (fewer when N < k).
  /// @param query a finite position.
  /// @param k     how many neighbours, >= 1.
  /// @return (index, squared distance) pairs.
  std::vector<std::pair<int, double>> nearest_k(const Eigen::Vector3d& query, int k) const;

  /// Every indexed point within `radius` of `center` (distance <= radius), nearest first.
  /// @param center a finite position.
  /// @param radius the search radius, >= 0.
  /// @return (index, squared distance) pairs.
  std::vector<std::pair<int, double>> within_radius(const Eigen::Vector3d& center,
                                                    double radius) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace tsplinemm::geometry

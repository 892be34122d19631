#pragma once
// What a fit needs from a raw scan, made robust to what scanners and colleagues produce:
// exact duplicate vertices welded (STL triangle soups, split UV seams), faces that collapse
// dropped, any units and offsets normalised (coordinates from 1e-30 to 1e30 work alike),
// normals and boundary flags computed on the full mesh, and very large scans subsampled to a
// fixed budget so memory and time stay bounded.
#include <Eigen/Core>
#include <memory>

#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::fit {

struct PrepareScanOptions {
  /// Most points kept for fitting; larger scans are subsampled evenly (0: keep all).
  int max_points = 1000000;
  /// Neighbours for point-cloud normals; `forward` orients them (towards the viewer).
  int normal_neighbors = 12;
  Eigen::Vector3d forward{0, 0, 1};
};

/// The scan in a normalised frame (centred, RMS radius 1; both over the points within 10 median
/// distances when a few stray far away) with per-point normals and flags.
struct PreparedScan {
  Eigen::MatrixX3d points;   ///< normalised positions
  Eigen::MatrixX3d normals;  ///< unit normals (mesh: area-weighted; points: PCA, oriented)
  Eigen::Matrix<bool, Eigen::Dynamic, 1> boundary;  ///< on a mesh boundary (empty: point cloud)
  Eigen::MatrixXi faces;  ///< welded triangles over `points` (empty: point cloud or subsampled)
  registration::Similarity to_scan;                  ///< normalised frame -> the scan's frame
  std::unique_ptr<geometry::PointCloudIndex> index;  ///< KD-tree over `points`
  int input_points = 0, welded_points = 0;
  int dropped_faces = 0;  ///< degenerate (also after welding) or repeats of an earlier face
  bool subsampled = false;
  double index_ms = 0;    ///< time to build the KD-tree
  double prepare_ms = 0;  ///< time to prepare it all (fit::prepare_fit_scan)
};

/// Prepares a scan (validated with io::validate_mesh first).
/// @throws tsplinemm::Error for an empty, non-finite or flat (all points equal) scan.
PreparedScan prepare_scan(const io::Mesh& scan, const PrepareScanOptions& options = {});

}  // namespace tsplinemm::fit

#pragma once
// Faces are nearly mirror-symmetric: where a scan has nothing (one side cut off, turned away
// from the scanner, covered by hair) but the other side was seen, the seen side reflected in
// the face's own symmetry plane is a far better guess than whatever the subspace does with no
// data. These weak targets go only to samples with no correspondence of their own.
#include <Eigen/Core>

namespace tsplinemm::registration {

/// Each sample's mirror sample across the plane x = `plane_x` of the model frame.
/// @param positions samples x 3, the model's mean face at the samples (model frame)
/// @param plane_x   the sagittal plane's x (the mean face's centroid x)
/// @param tolerance largest distance between a reflected sample and its mirror sample; samples
///                  without one get -1 (an asymmetric model gets no mirrored targets)
/// @return one index per sample (itself on the plane), or -1.
Eigen::VectorXi sample_mirrors(const Eigen::MatrixX3d& positions, double plane_x, double tolerance);

/// Gives each sample without data (w = 0) whose mirror sample has data that sample's target
/// reflected in the scan's own symmetry plane: the rigid G with G M T_m ~ T_j over the samples
/// seen on both sides (M: x -> -x), so neither the pose nor the face need be centred on x = 0.
/// With fewer than `min_pairs` such samples it moves by the mirror's correction reflected,
/// T_j = S_j + M (T_m - S_m).
/// @param mirror    sample_mirrors (-1: none)
/// @param weight    weight of a mirrored target relative to a real one, in [0, 1]
/// @param surface   samples x 3, the current surface S(u_j) the targets are for (model frame)
/// @param targets   samples x 3 targets T(u_j) (model frame), completed in place
/// @param weights   w(u_j), completed in place (weight x the mirror's weight)
/// @param min_pairs samples seen on both sides needed to estimate the symmetry plane
/// @return how many samples got a mirrored target.
int add_mirrored_targets(const Eigen::VectorXi& mirror, double weight,
                         const Eigen::MatrixX3d& surface, Eigen::MatrixX3d& targets,
                         Eigen::VectorXd& weights, int min_pairs = 50);

}  // namespace tsplinemm::registration

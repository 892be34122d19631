#pragma once
// Keys on any mesh (`tsplinemm transfer-keys`, _tsplinemm.key_surface): the fitted whole head's
// skin as the surface a target mesh binds to (transfer/bind_surface.h), with the side labels of
// its mouth and eye openings (transfer/opening_sides.h) and its keys by name; the keys written
// on the target (transfer/transfer_keys.h) and the target as glTF with them as morph targets.
#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tsplinemm/fit/fit_scan.h"
#include "tsplinemm/fit/whole_head.h"
#include "tsplinemm/io/gltf.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/model/blendshape_names.h"
#include "tsplinemm/model/morphable_model.h"
#include "tsplinemm/transfer/bind_surface.h"
#include "tsplinemm/transfer/opening_sides.h"

namespace tsplinemm::batch {

/// Keys by name and their per-vertex deltas.
struct NamedKeys {
  std::vector<std::string> names;
  std::vector<Eigen::MatrixX3d> deltas;
};

/// The whole head's keys in a naming style (model/blendshape_names.h): an ARKit key of two ICT
/// halves moves both, tongueOut (no expression) is all zeros.
NamedKeys head_keys(const model::Model& model, const fit::HeadMesh& head, model::NameStyle names);
/// The same taking the head's expression deltas (a key of one expression gets its delta moved,
/// not copied; head.expression_deltas is left empty).
NamedKeys head_keys(const model::Model& model, fit::HeadMesh&& head, model::NameStyle names);

/// The whole head of a fit in the fitted pose (the scan's): the neutral head moved by the keys
/// weighted by the fit's β averaged over the shape units (fit::pose_head), meeting the fitted face.
Eigen::MatrixX3d fitted_head(const model::Model& model, const fit::HeadRig& rig,
                             const fit::HeadMesh& head, const fit::FitResult& result);

/// How a target mesh takes the head's keys.
struct KeyTransferOptions {
  /// The head's parts the target binds to (ICT's names, model/head_parts.h).
  std::vector<std::string> parts = {"face", "head_and_neck", "mouth_socket"};
  /// Full motion up to this distance from the head, in eye distances (the fitted face's outer
  /// eye corners, iBUG 36-45).
  double full_distance = 0.2;
  /// No motion from this distance on, in eye distances.
  double zero_distance = 0.6;
  /// Fewer of the target's vertices within zero_distance than this fraction: the target is not
  /// over the face (an error, not a mesh of still keys).
  double min_bound_fraction = 0.05;
  /// The binding's other settings (its distances are set from the two above).
  transfer::BindOptions bind;
  transfer::OpeningOptions openings;
};

/// The surface a target binds to: the head's vertices (the pose the target lies over), the
/// chosen parts' triangles, the openings' side labels and the keys.
struct KeySurface {
  Eigen::MatrixX3d vertices;
  Eigen::MatrixXi faces;
  Eigen::VectorXi sides;
  NamedKeys keys;
  double eye_distance = 0;
};

/// The key surface of a whole head.
/// @param posed_head the head's V x 3 vertices as the target lies over them (e.g. pose_head's
///                   of the fitted expression: the scan's own pose), or empty: head.vertices
/// @throws tsplinemm::Error for an unknown part name or a posed head of the wrong size.
KeySurface key_surface(const model::Model& model, const fit::HeadRig& rig,
                       const fit::HeadMesh& head, const Eigen::MatrixX3d& posed_head,
                       model::NameStyle names, const KeyTransferOptions& options = {});

/// The keys written on a target mesh and how it was bound.
struct TargetKeys {
  transfer::BindResult bind;
  NamedKeys keys;  ///< per key, V_target x 3 deltas
};

/// Binds a target mesh (its vertices in the head's frame and units) and writes every key on it.
/// @throws tsplinemm::Error naming `what` when too few of its vertices lie near the head.
TargetKeys transfer_head_keys(const KeySurface& surface, const io::Mesh& target,
                              const KeyTransferOptions& options, const std::string& what);

/// The target as glTF (io/gltf.h): its faces (quads kept), its UVs when it has them, every key
/// as a morph target (still ones too), one part named `name`.
io::PartMesh target_part_mesh(const io::Mesh& target, const NamedKeys& keys,
                              const std::string& name);

/// The binding report as JSON (bound fraction, distances, fallbacks, timing).
nlohmann::json bind_report_json(const transfer::BindReport& report);

}  // namespace tsplinemm::batch

#pragma once
// One fit's files as `tsplinemm fit`, `fit-batch` and the Dask entry (python/tsplinemm_dask)
// write them: the fitted face, its neutral part, the fitted landmarks and the JSON report, each
// written atomically, all or none.
#include <nlohmann/json.hpp>
#include <string>

#include "tsplinemm/fit/fit_scan.h"
#include "tsplinemm/fit/whole_head.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/model/blendshape_names.h"
#include "tsplinemm/model/morphable_model.h"
#include "tsplinemm/texture/bake_texture.h"

namespace tsplinemm::batch {

/// Where a fit's files go; an empty path is not written.
struct FitFiles {
  std::string out;            ///< the fitted face (.obj, .ply, .stl; .glb: the whole head)
  std::string neutral_out;    ///< the identity part, expression removed
  std::string report;         ///< the JSON report
  std::string landmarks_out;  ///< the fitted face's iBUG-68 landmarks
  std::string report_output;  ///< the report's "output" (empty: `out`), for files written under
                              ///< a temporary name and renamed later
  std::string texture_out;    ///< the scan's colour baked onto the head's face UVs (PNG); a .glb
                              ///< output then wears it
  std::string run_key;        ///< the report's "run_key" when not empty: a batch run's
                              ///< (batch/resume.h)
};

/// What the whole-head outputs need (none: the face only; a .glb output then is refused).
struct HeadOutputs {
  const fit::HeadRig* rig = nullptr;  ///< the head's rig (fit::make_head_rig)
  bool whole_head = false;            ///< OBJ/PLY/STL outputs: the other parts after the face
  const io::Mesh* scan = nullptr;     ///< the fitted scan, for FitFiles::texture_out
  const std::vector<io::RgbImage>* textures = nullptr;  ///< its images (io/texture_files.h)
  texture::BakeOptions bake;                            ///< how the texture is baked
};

/// Whether this process asked glibc for transparent huge pages (GLIBC_TUNABLES holds
/// glibc.malloc.hugetlb=1): the report states the run's memory setting beside its times.
bool on_huge_pages();

/// The report of a fit as the CLI writes it: json::to_json(report), the expression weights by
/// name in `names`' style, "output" and "huge_pages".
nlohmann::json fit_report_json(const model::Model& model, const fit::FitResult& result,
                               const std::string& output, model::NameStyle names);

/// The line the CLI prints for a fit, from its report: {"output", "mean_distance", "converged",
/// "doubtful", "total_ms"} and "warnings" (the reliability's reasons) when doubtful.
/// @throws nlohmann::json::exception for a report without those
nlohmann::json report_line(const nlohmann::json& report);

/// Writes a fit's files (everything is computed first; each file is atomic, and should a later
/// one fail the earlier ones go too) and returns the line the CLI prints for it (report_line,
/// with "texture" when one is baked).
/// @throws tsplinemm::Error when a file cannot be written (no file of the fit is left).
nlohmann::json write_fit_files(const model::Model& model, const fit::FitResult& result,
                               const FitFiles& files, model::NameStyle names,
                               const HeadOutputs& head = {});

/// Writes one face as `fit` writes its outputs: .obj/.ply/.stl the face (template vertex order),
/// .glb the whole head made from it as a neutral face (with the keys as morph targets; `rig`
/// needed) in the pose `model_to_scan` (the head's parts follow the face through it).
void write_face_file(const std::string& path, const model::Model& model,
                     const Eigen::MatrixX3d& face, const registration::Similarity& model_to_scan,
                     const fit::HeadRig* rig, model::NameStyle names);

/// Reads a scan file (and its landmark file, when not empty) and fits it with `problem`.
/// @throws tsplinemm::Error when the scan cannot be read or fitted.
fit::FitResult fit_scan_file(const fit::FitProblem& problem, const std::string& scan,
                             const std::string& landmarks, const fit::FitOptions& options);

/// One scan of a batch: reads the scan (and its landmark file, when not empty), fits it with
/// `problem` (its model) and writes its files as write_fit_files does.
/// @throws tsplinemm::Error when the scan cannot be read or fitted, or a file written.
nlohmann::json fit_scan_files(const fit::FitProblem& problem, const std::string& scan,
                              const std::string& landmarks, const fit::FitOptions& options,
                              const FitFiles& files, model::NameStyle names);

}  // namespace tsplinemm::batch

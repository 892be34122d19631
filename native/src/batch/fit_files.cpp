#include "tsplinemm/batch/fit_files.h"

#include <algorithm>
#include <cstdlib>
#include <optional>
#include <vector>

#include "tsplinemm/batch/key_transfer.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"
#include "tsplinemm/io/gltf.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/io/png_image.h"
#include "tsplinemm/json/fit_json.h"
#include "tsplinemm/texture/mirror_texels.h"

namespace tsplinemm::batch {
namespace {

io::Mesh face_mesh(const model::Model& m, const Eigen::MatrixX3d& vertices) {
  io::Mesh mesh;
  mesh.vertices = vertices;
  mesh.polygons = m.template_faces;
  mesh.faces = io::triangulate_polygons(m.template_faces);
  return mesh;
}

// The whole head as OBJ/PLY/STL: the face as face_mesh writes it, the other parts after it.
io::Mesh head_mesh(const model::Model& m, const model::HeadParts& parts,
                   const Eigen::MatrixX3d& vertices) {
  io::Mesh mesh;
  mesh.vertices = vertices;
  const Eigen::Index face_faces = m.template_faces.rows(),
                     part_faces = parts.faces.rows() - parts.face_begin[1];
  mesh.polygons.resize(face_faces + part_faces, 4);
  mesh.polygons << m.template_faces, parts.faces.bottomRows(part_faces);
  mesh.faces = io::triangulate_polygons(mesh.polygons);
  return mesh;
}

// The parts the texture is baked for and worn by: ICT's face, UV tile 1001 (u in 0-1; the head
// and neck has its own tile, 1002, and keeps its default material).
const std::vector<std::string> kSkinParts = {"face"};

// The skin's faces of the head (kSkinParts) and their UV corners.
std::pair<Eigen::MatrixX4i, Eigen::MatrixX4i> skin_faces(const model::HeadParts& parts) {
  std::vector<Eigen::Index> rows;
  for (int k = 0; k < parts.parts(); ++k)
    if (std::find(kSkinParts.begin(), kSkinParts.end(), parts.names[k]) != kSkinParts.end())
      for (int f = parts.face_begin[k]; f < parts.face_begin[k + 1]; ++f) rows.push_back(f);
  Eigen::MatrixX4i faces(rows.size(), 4), uvs(rows.size(), 4);
  for (size_t r = 0; r < rows.size(); ++r) {
    faces.row(r) = parts.faces.row(rows[r]);
    uvs.row(r) = parts.face_uvs.row(rows[r]);
  }
  return {faces, uvs};
}

// Per head vertex its mirror vertex on the face (ICT's neutral face is left/right symmetric),
// -1 off the face, for the bake's mirroring.
Eigen::VectorXi skin_mirror(const model::HeadParts& parts) {
  Eigen::VectorXi mirror = Eigen::VectorXi::Constant(parts.vertices(), -1);
  mirror.head(parts.face_vertices()) =
      texture::mirror_vertices(parts.neutral.topRows(parts.face_vertices()));
  return mirror;
}

// The whole head as glTF: ICT's parts and UVs, the keys as morph targets (the head's expression
// deltas, taken: `head` keeps its vertices), the baked texture (if any, PNG bytes) on the skin.
io::PartMesh head_part_mesh(const model::Model& m, const model::HeadParts& parts,
                            fit::HeadMesh&& head, model::NameStyle names,
                            const std::string& texture_png) {
  io::PartMesh mesh;
  if (!texture_png.empty()) {
    mesh.base_colour_png = texture_png;
    mesh.textured_parts = kSkinParts;
  }
  mesh.vertices = head.vertices;
  mesh.faces = parts.faces;
  mesh.face_uvs = parts.face_uvs;
  mesh.uvs = parts.uvs;
  mesh.part_names = parts.names;
  mesh.part_face_begin = parts.face_begin;
  // The keys as the add-on names them (model/blendshape_names.h): an ARKit key of two ICT
  // halves moves both, tongueOut (no expression) is an empty target.
  NamedKeys keys = head_keys(m, std::move(head), names);
  mesh.target_names = std::move(keys.names);
  mesh.target_deltas = std::move(keys.deltas);
  return mesh;
}

// Writes one fit output: a .glb holds `glb` (the neutral whole head with its keys); OBJ/PLY/STL
// the face (and, with the whole head, the other parts after it) of `face`'s pose.
void write_fit_mesh(const std::string& path, const model::Model& m, const fit::HeadRig* rig,
                    const std::string* glb, const Eigen::MatrixX3d& face,
                    const Eigen::MatrixX3d* head_vertices) {
  if (io::is_glb_path(path)) {
    if (!glb) throw Error("'" + path + "': a .glb output needs the whole head's rig");
    io::write_file_atomically(path, *glb);
  } else if (head_vertices) {
    io::write_mesh(path, head_mesh(m, rig->parts, *head_vertices));
  } else {
    io::write_mesh(path, face_mesh(m, face));
  }
}

}  // namespace

bool on_huge_pages() {
  const char* tunables = std::getenv("GLIBC_TUNABLES");
  return tunables && std::string(tunables).find("glibc.malloc.hugetlb=1") != std::string::npos;
}

nlohmann::json fit_report_json(const model::Model& m, const fit::FitResult& result,
                               const std::string& output, model::NameStyle names) {
  nlohmann::json report = json::to_json(result.report);
  report["expressions"] = json::expression_weights_json(result.report, m.expression_names, names);
  report["output"] = output;
  report["huge_pages"] = on_huge_pages();  // the run's memory setting, with its times
  const char* policy = std::getenv("OMP_WAIT_POLICY");
  report["omp_wait_policy"] = policy ? policy : "";  // and its threads' (empty: libgomp's default)
  return report;
}

nlohmann::json report_line(const nlohmann::json& report) {
  const nlohmann::json& reliability = report.at("reliability");
  const bool doubtful = reliability.at("doubtful").get<bool>();
  nlohmann::json line = {{"output", report.at("output")},
                         {"mean_distance", report.at("mean_distance")},
                         {"converged", report.at("converged")},
                         {"doubtful", doubtful},
                         {"total_ms", report.at("stages").at("total_ms")}};
  if (doubtful) line["warnings"] = reliability.at("reasons");
  return line;
}

nlohmann::json write_fit_files(const model::Model& m, const fit::FitResult& result,
                               const FitFiles& files, model::NameStyle names,
                               const HeadOutputs& head_outputs) {
  const fit::HeadRig* rig = head_outputs.rig;
  const bool whole_head = rig && head_outputs.whole_head;
  // The whole head (rig given): the neutral head with its keys, and the fitted pose's head.
  std::optional<fit::HeadMesh> head;
  std::optional<Eigen::MatrixX3d> fitted_head;
  if (rig) {
    head = fit::whole_head(*rig, result.neutral, result.model_to_scan);
    if (whole_head || !files.texture_out.empty()) {
      fitted_head = batch::fitted_head(m, *rig, *head, result);
    }
  }
  nlohmann::json report = fit_report_json(
      m, result, files.report_output.empty() ? files.out : files.report_output, names);
  if (!files.run_key.empty()) report["run_key"] = files.run_key;
  // The texture, baked on the fitted pose's head (it lies on the scan), worn by the neutral's.
  std::string texture_png;
  nlohmann::json texture_line;
  if (!files.texture_out.empty()) {
    if (!rig || !head_outputs.scan || !head_outputs.textures)
      throw Error("'" + files.texture_out + "': a texture bake needs the head's rig and the scan");
    const auto [faces, face_uvs] = skin_faces(rig->parts);
    const texture::BakeOptions& bake = head_outputs.bake;
    const texture::BakeResult baked =
        texture::bake_texture(*fitted_head, faces, face_uvs, rig->parts.uvs, *head_outputs.scan,
                              *head_outputs.textures, bake, skin_mirror(rig->parts));
    texture_png = io::png_bytes(texture::to_rgb8(baked.image));
    const texture::BakeReport& r = baked.report;
    texture_line = {{"output", files.texture_out},
                    {"size", bake.size},
                    {"sampled", double(r.sampled_texels) / std::max<int64_t>(r.region_texels, 1)},
                    {"seam_max", r.seam_max},
                    {"seam_max_sampled", r.seam_max_sampled},
                    {"max_distance", r.max_distance},
                    {"mirrored", double(r.mirrored_texels) / std::max<int64_t>(r.region_texels, 1)},
                    {"bake_ms", r.ms}};
    report["texture"] = texture_line;
    report["texture"]["region_texels"] = r.region_texels;
    report["texture"]["sampled_texels"] = r.sampled_texels;
    report["texture"]["mirrored_texels"] = r.mirrored_texels;
    report["texture"]["filled_texels"] = r.filled_texels;
    report["texture"]["padded_texels"] = r.padded_texels;
    report["texture"]["seam_mean"] = r.seam_mean;
    report["texture"]["seam_edges"] = r.seam_edges;
    report["texture"]["stages_ms"] = {
        {"raster", r.raster_ms}, {"sample", r.sample_ms}, {"fill", r.fill_ms}};
  }
  // The .glb's bytes, once for every .glb output (each holds the neutral head with its keys).
  std::optional<std::string> glb;
  if (head && (io::is_glb_path(files.out) || io::is_glb_path(files.neutral_out)))
    glb = io::gltf_binary(head_part_mesh(m, rig->parts, std::move(*head), names, texture_png));
  // Each file is atomic; should a later one fail (disk full), the earlier ones of this scan go
  // too, so a scan leaves all of its files or none.
  std::vector<std::string> written;
  try {
    if (!files.texture_out.empty()) {
      io::write_file_atomically(files.texture_out, texture_png);
      written.push_back(files.texture_out);
    }
    if (!files.out.empty()) {
      write_fit_mesh(files.out, m, rig, glb ? &*glb : nullptr, result.fitted,
                     whole_head ? &*fitted_head : nullptr);
      written.push_back(files.out);
    }
    if (!files.neutral_out.empty()) {
      write_fit_mesh(files.neutral_out, m, rig, glb ? &*glb : nullptr, result.neutral,
                     whole_head ? &head->vertices : nullptr);
      written.push_back(files.neutral_out);
    }
    if (!files.landmarks_out.empty()) {
      io::write_landmarks(files.landmarks_out, result.report.landmarks);
      written.push_back(files.landmarks_out);
    }
    if (!files.report.empty()) io::write_file_atomically(files.report, report.dump(2) + "\n");
  } catch (...) {
    for (const std::string& path : written) io::remove_written(path);
    throw;
  }
  nlohmann::json line = report_line(report);
  if (!texture_line.is_null()) line["texture"] = texture_line;
  return line;
}

void write_face_file(const std::string& path, const model::Model& m, const Eigen::MatrixX3d& face,
                     const registration::Similarity& model_to_scan, const fit::HeadRig* rig,
                     model::NameStyle names) {
  std::optional<std::string> glb;
  if (rig && io::is_glb_path(path))
    glb = io::gltf_binary(
        head_part_mesh(m, rig->parts, fit::whole_head(*rig, face, model_to_scan), names, ""));
  write_fit_mesh(path, m, rig, glb ? &*glb : nullptr, face, nullptr);
}

fit::FitResult fit_scan_file(const fit::FitProblem& problem, const std::string& scan,
                             const std::string& landmarks, const fit::FitOptions& options) {
  const io::Mesh mesh = io::read_mesh(scan);
  std::optional<io::Landmarks> marks;
  if (!landmarks.empty()) marks = io::read_landmarks(landmarks);
  return fit::fit_scan(problem, mesh, marks ? &*marks : nullptr, options);
}

nlohmann::json fit_scan_files(const fit::FitProblem& problem, const std::string& scan,
                              const std::string& landmarks, const fit::FitOptions& options,
                              const FitFiles& files, model::NameStyle names) {
  return write_fit_files(*problem.model, fit_scan_file(problem, scan, landmarks, options), files,
                         names);
}

}  // namespace tsplinemm::batch

#include "tsplinemm/model/model_pictures.h"

#include <algorithm>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/png_image.h"
#include "tsplinemm/spline/basis.h"

namespace tsplinemm::model {
namespace {

// One distinct colour per shape unit A, B1, B2, C, D1, D2, E, F, G.
constexpr uint8_t kUnitColours[kShapeUnitCount][3] = {
    {240, 200, 90}, {120, 170, 240}, {80, 120, 220},  {240, 140, 60}, {150, 220, 140},
    {90, 180, 100}, {230, 80, 90},   {190, 120, 200}, {200, 200, 200}};

// Maps parameter space onto the image (t up), keeping the aspect ratio.
struct Frame {
  spline::Rect d;
  int size;
  double x(double s) const { return (s - d.s0) / d.width() * (size - 1); }
  double y(double t) const { return (d.t1 - t) / d.height() * (size - 1); }
};

void draw_cells(io::RgbImage& img, const spline::TMesh& tmesh, const Frame& f) {
  const uint8_t grey[3] = {110, 110, 110};
  for (const spline::Rect& r : tmesh.cells) {
    img.line(f.x(r.s0), f.y(r.t0), f.x(r.s1), f.y(r.t0), grey);
    img.line(f.x(r.s0), f.y(r.t1), f.x(r.s1), f.y(r.t1), grey);
    img.line(f.x(r.s0), f.y(r.t0), f.x(r.s0), f.y(r.t1), grey);
    img.line(f.x(r.s1), f.y(r.t0), f.x(r.s1), f.y(r.t1), grey);
  }
}

void draw_landmarks(io::RgbImage& img, const Model& model, const Frame& f) {
  const uint8_t black[3] = {0, 0, 0};
  for (int k = 0; k < model.landmark_params.rows(); ++k)
    if (model.landmark_params.row(k).allFinite())
      img.disc(f.x(model.landmark_params(k, 0)), f.y(model.landmark_params(k, 1)), 2.5, black);
}

}  // namespace

void write_shape_unit_map(const Model& model, const std::string& png_path, int size) {
  if (size < 16 || size > 8192) throw Error("picture size must be between 16 and 8192 pixels");
  const spline::Basis basis(model.tmesh);
  const Frame f{model.tmesh.domain, size};
  Eigen::MatrixX2d pixels(size * size, 2);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x)
      pixels.row(y * size + x) << f.d.s0 + f.d.width() * x / (size - 1),
          f.d.t1 - f.d.height() * y / (size - 1);
  const spline::SparseMatrixR b = basis.matrix(pixels);
  io::RgbImage img(size, size);
  for (int p = 0; p < b.rows(); ++p) {
    int best = -1;
    double best_value = -1;
    for (spline::SparseMatrixR::InnerIterator it(b, p); it; ++it)
      if (it.value() > best_value) best_value = it.value(), best = it.col();
    if (best >= 0) img.set(p % size, p / size, kUnitColours[model.shape_unit(best)]);
  }
  draw_cells(img, model.tmesh, f);
  const uint8_t dark[3] = {40, 40, 40};
  for (int i = 0; i < model.control_points(); ++i)
    img.disc(f.x(model.tmesh.knots(i, 0)), f.y(model.tmesh.knots(i, 1)), 1.2, dark);
  draw_landmarks(img, model, f);
  // Legend: one swatch per unit in the top-left corner, in A..G order.
  for (int u = 0; u < kShapeUnitCount; ++u)
    for (int dy = 0; dy < 14; ++dy)
      for (int dx = 0; dx < 14; ++dx) img.set(8 + dx, 8 + u * 18 + dy, kUnitColours[u]);
  io::write_png(png_path, img);
}

void write_template_heat_map(const Model& model, const Eigen::VectorXd& values, double max_value,
                             const std::string& png_path, int size) {
  if (values.size() != model.template_vertices())
    throw Error("heat map needs one value per template vertex");
  const Frame f{model.tmesh.domain, size};
  io::RgbImage img(size, size, 235);
  draw_cells(img, model.tmesh, f);
  std::vector<int> order(values.size());
  for (int i = 0; i < values.size(); ++i) order[i] = i;
  // Largest values last so hot spots stay visible where points crowd.
  std::sort(order.begin(), order.end(), [&](int a, int b) { return values(a) < values(b); });
  for (int v : order) {
    uint8_t rgb[3];
    io::heat_colour(max_value > 0 ? values(v) / max_value : 0, rgb);
    img.disc(f.x(model.template_params(v, 0)), f.y(model.template_params(v, 1)), 1.5, rgb);
  }
  draw_landmarks(img, model, f);
  io::write_png(png_path, img);
}

}  // namespace tsplinemm::model

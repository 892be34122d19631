#include "tsplinemm/io/png_image.h"

#include <png.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"

namespace tsplinemm::io {

void RgbImage::line(double x0, double y0, double x1, double y1, const uint8_t rgb[3]) {
  const int steps = static_cast<int>(std::ceil(std::max(std::abs(x1 - x0), std::abs(y1 - y0)))) + 1;
  for (int i = 0; i <= steps; ++i) {
    const double a = static_cast<double>(i) / steps;
    set(static_cast<int>(std::lround(x0 + a * (x1 - x0))),
        static_cast<int>(std::lround(y0 + a * (y1 - y0))), rgb);
  }
}

void RgbImage::disc(double x, double y, double radius, const uint8_t rgb[3]) {
  for (int dy = -static_cast<int>(radius); dy <= radius; ++dy)
    for (int dx = -static_cast<int>(radius); dx <= radius; ++dx)
      if (dx * dx + dy * dy <= radius * radius)
        set(static_cast<int>(std::lround(x)) + dx, static_cast<int>(std::lround(y)) + dy, rgb);
}

std::string png_bytes(const RgbImage& image) {
  std::string out;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info || setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    throw Error("encoding a PNG image failed");
  }
  png_set_write_fn(
      png, &out,
      [](png_structp p, png_bytep data, png_size_t length) {
        static_cast<std::string*>(png_get_io_ptr(p))->append(reinterpret_cast<char*>(data), length);
      },
      nullptr);
  png_set_IHDR(png, info, image.width, image.height, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (int y = 0; y < image.height; ++y)
    png_write_row(png, const_cast<png_bytep>(image.pixels.data() + 3 * size_t(y) * image.width));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return out;
}

void write_png(const std::string& path, const RgbImage& image) {
  write_file_atomically(path, png_bytes(image));
}

void heat_colour(double v, uint8_t rgb[3]) {
  v = std::clamp(std::isfinite(v) ? v : 1.0, 0.0, 1.0);
  // Piecewise-linear blue -> cyan -> green -> yellow -> red.
  const double stops[5][3] = {
      {20, 30, 140}, {0, 170, 220}, {40, 190, 60}, {240, 220, 0}, {220, 30, 20}};
  const double x = v * 4;
  const int i = std::min(3, static_cast<int>(x));
  const double a = x - i;
  for (int c = 0; c < 3; ++c)
    rgb[c] = static_cast<uint8_t>(std::lround(stops[i][c] * (1 - a) + stops[i + 1][c] * a));
}

}  // namespace tsplinemm::io

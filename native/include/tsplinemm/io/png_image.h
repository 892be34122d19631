#pragma once
// A minimal RGB raster for the pictures the tools write (shape-unit map, error heat maps).
#include <cstdint>
#include <string>
#include <vector>

namespace tsplinemm::io {

struct RgbImage {
  int width = 0, height = 0;
  std::vector<uint8_t> pixels;  ///< row-major RGB, row 0 at the top

  RgbImage(int w, int h, uint8_t grey = 255) : width(w), height(h), pixels(3 * w * h, grey) {}
  void set(int x, int y, const uint8_t rgb[3]) {
    if (x < 0 || y < 0 || x >= width || y >= height) return;
    for (int c = 0; c < 3; ++c) pixels[3 * (y * width + x) + c] = rgb[c];
  }
  /// Axis-aligned line (or any segment, rasterised by steps).
  void line(double x0, double y0, double x1, double y1, const uint8_t rgb[3]);
  void disc(double x, double y, double radius, const uint8_t rgb[3]);
};

/// The image as the bytes of an 8-bit RGB PNG (libpng).
std::string png_bytes(const RgbImage& image);

/// Writes png_bytes(image) atomically (io/files.h).
void write_png(const std::string& path, const RgbImage& image);

/// Colour map for heat maps: 0 -> dark blue, 0.5 -> green/yellow, 1 -> red (clamped).
void heat_colour(double value, uint8_t rgb[3]);

}  // namespace tsplinemm::io

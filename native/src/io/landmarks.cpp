#include "tsplinemm/io/landmarks.h"

#include <array>
#include <charconv>
#include <cmath>
#include <string_view>
#include <vector>

#include "text_fields.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"

namespace tsplinemm::io {
namespace {

std::vector<std::string_view> split_fields(std::string_view line) {
  std::vector<std::string_view> fields;
  size_t i = 0;
  const auto is_separator = [](char c) { return c == ' ' || c == '\t' || c == ',' || c == '\r'; };
  while (i < line.size()) {
    while (i < line.size() && is_separator(line[i])) ++i;
    const size_t start = i;
    while (i < line.size() && !is_separator(line[i])) ++i;
    if (i > start) fields.push_back(line.substr(start, i - start));
  }
  return fields;
}

void append_number(std::string& out, double value) {
  char buffer[32];
  out.append(buffer, std::to_chars(buffer, buffer + sizeof buffer, value).ptr);
}

}  // namespace

Landmarks read_landmarks(const std::string& path) {
  return parse_landmarks(read_file_bytes(path), path);
}

// `path` only names the source in messages.
Landmarks parse_landmarks(std::string_view text, const std::string& path) {
  text = strip_utf8_bom(text);

  std::vector<int> indices;
  std::vector<std::array<double, 3>> positions;
  std::array<int, kLandmarkCount> line_of_index;  // where each index was first given, or 0
  line_of_index.fill(0);

  size_t pos = 0;
  for (int line_number = 1; pos < text.size(); ++line_number) {
    size_t newline = text.find('\n', pos);
    if (newline == std::string_view::npos) newline = text.size();
    std::string_view line(text.data() + pos, newline - pos);
    pos = newline + 1;
    if (const size_t hash = line.find('#'); hash != std::string_view::npos) {
      line = line.substr(0, hash);
    }
    const auto fields = split_fields(line);
    if (fields.empty()) continue;
    const std::string where = "'" + path + "' line " + std::to_string(line_number);
    if (fields.size() != 4) {
      throw Error(where + ": expected INDEX X Y Z, got " + std::to_string(fields.size()) +
                  " values (comment out headers with '#')");
    }
    int index = 0;
    if (!parse_whole(fields[0], &index)) {
      throw Error(where + ": landmark index '" + std::string(fields[0]) +
                  "' is not a whole number (comment out a header line with '#')");
    }
    if (index < 0 || index >= kLandmarkCount) {
      throw Error(where + ": landmark index " + std::to_string(index) +
                  " is outside 0..67 (0-based iBUG-68)");
    }
    if (line_of_index[index] != 0) {
      throw Error(where + ": landmark " + std::to_string(index) + " is already given on line " +
                  std::to_string(line_of_index[index]));
    }
    std::array<double, 3> xyz;
    for (int k = 0; k < 3; ++k) {
      if (!parse_whole(fields[k + 1], &xyz[k])) {
        throw Error(where + ": '" + std::string(fields[k + 1]) + "' is not a number");
      }
      if (!std::isfinite(xyz[k])) {
        throw Error(where + ": coordinate '" + std::string(fields[k + 1]) + "' is not finite");
      }
    }
    line_of_index[index] = line_number;
    indices.push_back(index);
    positions.push_back(xyz);
  }
  if (indices.empty())
    throw Error("'" + path + "' holds no landmarks (expected INDEX X Y Z lines)");

  Landmarks landmarks;
  const Eigen::Index count = static_cast<Eigen::Index>(indices.size());
  landmarks.indices = Eigen::Map<const Eigen::VectorXi>(indices.data(), count);
  landmarks.positions.resize(count, 3);
  for (Eigen::Index i = 0; i < count; ++i) {
    landmarks.positions.row(i) << positions[i][0], positions[i][1], positions[i][2];
  }
  return landmarks;
}

void validate_landmarks(const Landmarks& landmarks, const std::string& what) {
  if (landmarks.indices.size() != landmarks.positions.rows()) {
    throw Error(what + ": " + std::to_string(landmarks.indices.size()) + " indices but " +
                std::to_string(landmarks.positions.rows()) + " positions");
  }
  if (landmarks.indices.size() == 0) throw Error(what + ": no landmarks");
  std::array<bool, kLandmarkCount> seen{};
  for (Eigen::Index i = 0; i < landmarks.indices.size(); ++i) {
    const int index = landmarks.indices[i];
    if (index < 0 || index >= kLandmarkCount) {
      throw Error(what + ": landmark index " + std::to_string(index) +
                  " is outside 0..67 (0-based iBUG-68)");
    }
    if (seen[index]) throw Error(what + ": landmark " + std::to_string(index) + " is repeated");
    seen[index] = true;
    if (!landmarks.positions.row(i).allFinite()) {
      throw Error(what + ": landmark " + std::to_string(index) + " has a non-finite position");
    }
  }
}

void write_landmarks(const std::string& path, const Landmarks& landmarks) {
  validate_landmarks(landmarks, "landmarks for '" + path + "'");
  std::string out = "# iBUG-68 landmarks (0-based index), one a line: INDEX X Y Z\n";
  for (Eigen::Index i = 0; i < landmarks.indices.size(); ++i) {
    out += std::to_string(landmarks.indices[i]);
    for (int k = 0; k < 3; ++k) {
      out += ' ';
      append_number(out, landmarks.positions(i, k));
    }
    out += '\n';
  }
  write_file_atomically(path, out);
}

}  // namespace tsplinemm::io

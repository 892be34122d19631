#pragma once
// Landmark files: one landmark a line, `INDEX X Y Z`, where INDEX is the 0-based iBUG-68
// (Multi-PIE) landmark number 0..67. `#` starts a comment; blank lines are ignored; values are
// separated by whitespace and/or commas.
#include <Eigen/Core>
#include <string>
#include <string_view>

namespace tsplinemm::io {

/// The number of iBUG-68 landmarks; valid indices are 0..kLandmarkCount - 1.
constexpr int kLandmarkCount = 68;

/// A subset of the iBUG-68 landmarks, in file order.
struct Landmarks {
  /// L iBUG-68 indices, each in 0..67, no repeats.
  Eigen::VectorXi indices;
  /// L x 3 positions, row i belonging to indices[i].
  Eigen::MatrixX3d positions;
};

/// Reads a landmark file.
/// @param path the file to read.
/// @return the landmarks in file order.
/// @throws tsplinemm::Error naming the file and line for a malformed line, an index outside
///         0..67, a repeated index, a non-finite value, or a file without landmarks.
Landmarks read_landmarks(const std::string& path);

/// Parses the text of a landmark file, as read_landmarks does (it calls this).
/// @param text the file's contents.
/// @param name how to name the source in error messages (quoted), e.g. the file path.
/// @throws tsplinemm::Error as read_landmarks; never anything else for any bytes.
Landmarks parse_landmarks(std::string_view text, const std::string& name);

/// Checks that there is at least one landmark, indices and positions match in length, indices are
/// in 0..67 without repeats, and positions are finite.
/// @param landmarks the landmarks to check.
/// @param what how to name them in the error message.
/// @throws tsplinemm::Error naming the first violation.
void validate_landmarks(const Landmarks& landmarks, const std::string& what);

/// Writes landmarks as `INDEX X Y Z` lines (shortest round-trip decimals) under a comment header.
/// The file is written to a temporary name and renamed, so a failure leaves no partial file.
/// @param path the destination file.
/// @param landmarks the landmarks; validated first.
void write_landmarks(const std::string& path, const Landmarks& landmarks);

}  // namespace tsplinemm::io

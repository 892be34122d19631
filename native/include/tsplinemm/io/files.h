#pragma once
// Whole files: reading them into memory, and writing them atomically (a temporary file renamed
// into place) so that a failed write never leaves a partial file. Every failure throws
// tsplinemm::Error with a one-line message that names the file.
#include <string>

namespace tsplinemm::io {

/// Reads a whole file into memory.
/// @param path the file to read.
/// @throws tsplinemm::Error naming the file when it is missing, a folder, or unreadable.
std::string read_file_bytes(const std::string& path);

/// Reads a whole file into `bytes`, reusing its capacity (for loops over many files).
/// @param path the file to read.
/// @param bytes replaced by the file's contents.
/// @throws tsplinemm::Error as read_file_bytes(path).
void read_file_bytes(const std::string& path, std::string* bytes);

/// The file a write to `path` changes: `path`, or where its symbolic links lead (also when that
/// file does not exist yet).
/// @param path a file path.
std::string write_destination(const std::string& path);

/// Removes what a write to `path` wrote (the file write_destination names) when it is a regular
/// file; leaves links, terminals and pipes alone.
/// @param path a path given to a writer.
void remove_written(const std::string& path);

/// Writes `bytes` to a temporary file beside `path` and renames it into place, so a failure never
/// leaves a partial file at `path`. A symbolic link is written through (the file it points to is
/// replaced, the link stays); a path that is not a regular file (a terminal, a pipe) is written
/// in place.
/// @param path the destination file.
/// @param bytes the complete file contents.
void write_file_atomically(const std::string& path, const std::string& bytes);

/// Creates the output folder `dir` and its parents (nothing when it exists).
/// @throws tsplinemm::Error naming the folder when it cannot be created.
void make_folder(const std::string& dir);

}  // namespace tsplinemm::io

#pragma once
// The scan list of `fit-batch` (and of the Dask entry): one scan per line, optionally followed by
// its landmark file; and the files written per scan, named after it.
#include <string>
#include <vector>

namespace tsplinemm::batch {

/// One line of a scan list.
struct BatchEntry {
  std::string scan;         ///< the scan's path (relative paths resolved against the list's folder)
  std::string landmarks;    ///< its landmark file ("" when none)
  std::string stem;         ///< the scan's file name without extension: its outputs' names
  bool cut_before = false;  ///< a sequence list's `cut` line comes before this scan
};

/// The summary's file name in the output folder.
inline constexpr const char* kBatchSummary = "batch.json";

/// The files written for a scan named `stem`: <stem>.obj, <stem>_neutral.obj, <stem>.json and,
/// when `landmarks`, <stem>_landmarks.txt (in this order).
std::vector<std::string> batch_outputs(const std::string& stem, bool landmarks);

/// Reads a scan list: one scan per line, optionally followed by its landmark file (separated by
/// a tab, or by spaces when the paths have none); blank lines and '#' comments are skipped;
/// relative paths are relative to the list file's folder.
/// @throws tsplinemm::Error for an unreadable list, a line of more than two paths, a list naming
/// no scan, or two scans whose outputs would overwrite each other (or the summary).
std::vector<BatchEntry> read_batch_list(const std::string& path);

/// A sequence's frames in time order (fit-sequence): a scan list as read_batch_list reads it, in
/// which a line `cut` marks a cut (a new shot: no smoothing across it) before the next scan; or
/// a folder: its .obj, .ply and .stl files by name, each with <stem>_landmarks.txt beside it when
/// there is one.
/// @throws tsplinemm::Error as read_batch_list, and for a folder without scans
std::vector<BatchEntry> read_sequence_list(const std::string& path);

}  // namespace tsplinemm::batch

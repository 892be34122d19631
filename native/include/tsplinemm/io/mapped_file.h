#pragma once
// A whole file as read-only bytes, memory-mapped with MAP_POPULATE: one system call brings the
// pages in from the page cache, where reading into a fresh buffer would zero and copy every page
// (the dominant cost for large binary scans and model files). Falls back to reading when the
// file cannot be mapped (a pipe, an empty file).
#include <string>
#include <string_view>

namespace tsplinemm::io {

class MappedFile {
 public:
  /// @param path the file to map.
  /// @throws tsplinemm::Error naming the file when it is missing, a folder, or unreadable.
  explicit MappedFile(const std::string& path);
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  /// The file's contents (valid while the MappedFile lives).
  std::string_view bytes() const;

 private:
  void* map_ = nullptr;
  size_t size_ = 0;
  std::string fallback_;
};

}  // namespace tsplinemm::io

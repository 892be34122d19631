#include "tsplinemm/io/mapped_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"

namespace tsplinemm::io {

MappedFile::MappedFile(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec))
    throw Error("'" + path + "' is a folder, not a file");
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error("cannot read '" + path + "': " + std::strerror(errno));
  struct stat info;
  if (::fstat(fd, &info) == 0 && S_ISREG(info.st_mode) && info.st_size > 0) {
    void* map = ::mmap(nullptr, static_cast<size_t>(info.st_size), PROT_READ,
                       MAP_PRIVATE | MAP_POPULATE, fd, 0);
    if (map != MAP_FAILED) {
      map_ = map;
      size_ = static_cast<size_t>(info.st_size);
    }
  }
  ::close(fd);
  if (!map_) fallback_ = read_file_bytes(path);
}

MappedFile::~MappedFile() {
  if (map_) ::munmap(map_, size_);
}

std::string_view MappedFile::bytes() const {
  return map_ ? std::string_view(static_cast<const char*>(map_), size_)
              : std::string_view(fallback_);
}

}  // namespace tsplinemm::io

#include "tsplinemm/io/files.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>

#include "tsplinemm/core/error.h"

namespace tsplinemm::io {

namespace fs = std::filesystem;

void read_file_bytes(const std::string& path, std::string* bytes) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw Error("'" + path + "' is a folder, not a file");
  if (!fs::exists(path, ec)) throw Error("cannot read '" + path + "': no such file");
  std::FILE* file = std::fopen(path.c_str(), "rb");
  if (!file) throw Error("cannot read '" + path + "': " + std::strerror(errno));
  // Read straight into the buffer by the reported size, then on to the end: pipes and /proc
  // files report no size.
  const auto reported = fs::file_size(path, ec);
  bytes->resize(ec ? 0 : static_cast<size_t>(reported));
  size_t total = std::fread(bytes->data(), 1, bytes->size(), file);
  bytes->resize(total);
  char chunk[1 << 16];
  size_t got;
  while ((got = std::fread(chunk, 1, sizeof chunk, file)) > 0) bytes->append(chunk, got);
  const bool failed = std::ferror(file);
  std::fclose(file);
  if (failed) throw Error("cannot read '" + path + "': read error");
}

std::string read_file_bytes(const std::string& path) {
  std::string bytes;
  read_file_bytes(path, &bytes);
  return bytes;
}

std::string write_destination(const std::string& path) {
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);  // through links
  if (fs::exists(status)) {
    // A terminal or pipe keeps its own name (/dev/stdout leads to a pipe without a path).
    if (!fs::is_regular_file(status)) return path;
    const fs::path resolved = fs::canonical(path, ec);
    return ec ? path : resolved.string();
  }
  // Not there yet: links are followed by hand, so a link to a file to be written resolves too.
  fs::path p = path;
  for (int hops = 0; hops < 40 && fs::is_symlink(fs::symlink_status(p, ec)); ++hops) {
    const fs::path target = fs::read_symlink(p, ec);
    if (ec) break;
    p = target.is_absolute() ? target : p.parent_path() / target;
  }
  return p.string();
}

void remove_written(const std::string& path) {
  std::error_code ec;
  const std::string destination = write_destination(path);
  if (fs::is_regular_file(fs::symlink_status(destination, ec))) fs::remove(destination, ec);
}

void write_file_atomically(const std::string& path, const std::string& bytes) {
  std::error_code ec;
  // A symbolic link is written through (renaming onto it would replace the link itself), and
  // what is not a regular file (a terminal, a pipe, /dev/stdout) is written as it is: there is
  // nothing to rename onto and nothing a partial write could leave behind.
  const std::string destination = write_destination(path);
  const fs::file_status status = fs::status(destination, ec);
  if (fs::exists(status) && !fs::is_regular_file(status)) {
    if (fs::is_directory(status)) throw Error("cannot write '" + path + "': it is a folder");
    std::FILE* stream = std::fopen(destination.c_str(), "wb");
    if (!stream) throw Error("cannot write '" + path + "': " + std::strerror(errno));
    const bool ok = std::fwrite(bytes.data(), 1, bytes.size(), stream) == bytes.size();
    if (std::fclose(stream) != 0 || !ok) throw Error("writing '" + path + "' failed");
    return;
  }
  // The pid keeps two processes writing the same path from sharing a temp file.
  const std::string temp = destination + ".tmp-" + std::to_string(::getpid());
  std::FILE* file = std::fopen(temp.c_str(), "wb");
  if (!file) {
    throw Error("cannot write '" + path + "': " + std::strerror(errno) +
                " (is the folder there and writable?)");
  }
  const bool written = std::fwrite(bytes.data(), 1, bytes.size(), file) == bytes.size();
  const bool closed = std::fclose(file) == 0;
  if (!written || !closed) {
    std::remove(temp.c_str());
    throw Error("writing '" + path + "' failed (disk full?)");
  }
  if (std::rename(temp.c_str(), destination.c_str()) != 0) {
    const std::string reason = std::strerror(errno);
    std::remove(temp.c_str());
    throw Error("cannot move the output into place at '" + path + "': " + reason);
  }
}

void make_folder(const std::string& dir) {
  std::error_code failed_to_create;
  fs::create_directories(dir, failed_to_create);
  if (failed_to_create)
    throw Error("cannot create the output folder '" + dir + "': " + failed_to_create.message());
}

}  // namespace tsplinemm::io

// Reading the files a cell names (the cell file, its PNML net, assemblies, catalogs, the tokens
// file) as hostile input: only regular files, only up to a size limit, never blocking on a FIFO
// or a device, and errors that name the file without quoting what is in it.
#pragma once

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>

namespace cellvisor {

// The largest file read as input: far above any real cell, PNML net or assembly, far below
// what would exhaust memory.
inline constexpr std::uintmax_t kMaxInputFileBytes = 16u * 1024 * 1024;

// A file that cannot be used as input; what() names the file and the reason.
class InputFileError : public std::runtime_error {
 public:
  InputFileError(const std::filesystem::path& file, std::string reason)
      : std::runtime_error(file.string() + ": " + reason), reason_(std::move(reason)) {}
  // The reason alone, for messages that name the file already.
  const std::string& reason() const { return reason_; }

 private:
  std::string reason_;
};

// What kind of file `mode` is, in words ("a FIFO", "a directory").
inline const char* file_kind(mode_t mode) {
  if (S_ISREG(mode)) return "a regular file";
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a regular file";
}

// The whole content of a regular file of at most max_bytes. The file is opened without
// blocking (a FIFO with no writer does not hang the caller), checked on the open descriptor
// and read up to the limit only, so /dev/zero or a growing file cannot take the memory.
inline std::string read_input_file(const std::filesystem::path& path,
                                   std::uintmax_t max_bytes = kMaxInputFileBytes) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
  if (fd < 0) {
    const int err = errno;
    if (err == ENOENT) throw InputFileError(path, "no such file");
    throw InputFileError(path, std::string("cannot open: ") + std::strerror(err));
  }
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0)
    throw InputFileError(path, std::string("cannot read: ") + std::strerror(errno));
  if (!S_ISREG(st.st_mode))
    throw InputFileError(path, std::string("is ") + file_kind(st.st_mode) + ", not a regular file");
  const auto too_big = [&] {
    return InputFileError(path,
                          "is larger than the limit of " + std::to_string(max_bytes) + " bytes");
  };
  if (static_cast<std::uintmax_t>(st.st_size) > max_bytes) throw too_big();
  std::string text;
  text.resize(static_cast<std::size_t>(st.st_size));
  std::size_t used = 0;
  for (;;) {
    if (used == text.size()) {
      if (text.size() > max_bytes) throw too_big();  // it grew while being read
      text.resize(text.size() + 4096);
    }
    const ssize_t n = ::read(fd, text.data() + used, text.size() - used);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw InputFileError(path, std::string("cannot read: ") + std::strerror(errno));
    }
    if (n == 0) break;
    used += static_cast<std::size_t>(n);
  }
  if (used > max_bytes) throw too_big();
  text.resize(used);
  return text;
}

// A JSON parser's message without the bytes it quotes ("...; last read: 'r'"): the file may not
// be the one the user meant, and its content is not for the error message.
inline std::string without_quoted_input(std::string message) {
  const auto pos = message.find("; last read: '");
  if (pos == std::string::npos) return message;
  const auto expected = message.find("'; expected ", pos);
  message.erase(pos, expected == std::string::npos ? std::string::npos : expected + 1 - pos);
  return message;
}

// The deepest nesting of arrays and objects accepted in JSON input (a cell file, an assembly, a
// catalog, an API request): far above any real document, far below what the recursive walks
// over a parsed document (schema checks, substitution, printing) can take on their stack.
inline constexpr std::size_t kMaxJsonNesting = 64;

// How deeply JSON text nests arrays and objects, counted on the text without parsing it
// (brackets inside strings do not count). Counting stops as soon as the depth passes `limit`,
// so a hostile document costs no more than the first limit+1 brackets.
inline std::size_t json_nesting_depth(std::string_view text,
                                      std::size_t limit = kMaxJsonNesting) {
  std::size_t depth = 0, deepest = 0;
  bool in_string = false, escaped = false;
  for (char c : text) {
    if (in_string) {
      if (escaped)
        escaped = false;
      else if (c == '\\')
        escaped = true;
      else if (c == '"')
        in_string = false;
      continue;
    }
    if (c == '"')
      in_string = true;
    else if (c == '[' || c == '{') {
      if (++depth > deepest && (deepest = depth) > limit) return deepest;
    } else if ((c == ']' || c == '}') && depth > 0) {
      --depth;
    }
  }
  return deepest;
}

// The words for a document that nests deeper than kMaxJsonNesting.
inline std::string too_deeply_nested() {
  return "nests arrays and objects deeper than " + std::to_string(kMaxJsonNesting) + " levels";
}

}  // namespace cellvisor

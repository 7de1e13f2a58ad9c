#include "tokens_file.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <cellvisor/files.hpp>
#include <cstdio>
#include <stdexcept>

namespace cellvisor::server {

namespace {

std::string octal(mode_t mode) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "%04o", static_cast<unsigned>(mode & 07777));
  return buf;
}

}  // namespace

api::TokenStore load_tokens_file(const std::filesystem::path& file,
                                 std::vector<std::string>& warnings) {
  const std::string where = file.string() + ": ";
  // The content is read first: a missing, special or huge file is refused without blocking.
  const std::string text = read_input_file(file);
  struct stat st {};
  if (::stat(file.c_str(), &st) != 0)
    throw std::runtime_error(where + "cannot read its permissions");
  const uid_t me = ::geteuid();
  if (st.st_uid != me && st.st_uid != 0)
    throw std::runtime_error(where + "is owned by uid " + std::to_string(st.st_uid) +
                             ", neither root nor the user cellvisord runs as (uid " +
                             std::to_string(me) +
                             "); refusing a tokens file another user controls");
  if (st.st_mode & (S_IWGRP | S_IWOTH))
    throw std::runtime_error(where + "permissions " + octal(st.st_mode) +
                             " let others change who may log in; refusing it (chmod go-w " +
                             file.string() + ")");
  const std::filesystem::path folder = std::filesystem::absolute(file).parent_path();
  struct stat dir {};
  if (::stat(folder.c_str(), &dir) == 0 && (dir.st_mode & S_IWOTH) && !(dir.st_mode & S_ISVTX))
    throw std::runtime_error(where + "its folder " + folder.string() + " (permissions " +
                             octal(dir.st_mode) + ") lets anyone replace the file; refusing it");
  if (st.st_mode & S_IROTH)
    warnings.push_back(
        where + "permissions " + octal(st.st_mode) +
        " let every user read the token digests (a short token can be guessed from its digest); "
        "chmod o-r " +
        file.string());
  return api::TokenStore::parse(text, file.string());
}

}  // namespace cellvisor::server

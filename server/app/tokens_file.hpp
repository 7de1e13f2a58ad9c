// The --tokens file as cellvisord reads it: a file that grants admin rights is refused if anyone
// but its owner could change it, as sshd's StrictModes does for authorized_keys.
#pragma once

#include <cellvisor/server/api/tokens.hpp>
#include <filesystem>
#include <string>
#include <vector>

namespace cellvisor::server {

// Reads and parses the tokens file. Throws std::runtime_error naming the file and the reason for
// a file that is missing, not a regular file, too large, writable by group or others, in a folder
// others may write to (without the sticky bit), owned by another user than root or the one
// running cellvisord, or with a bad or duplicate line. A file others may read is accepted with
// a warning in `warnings` (it holds digests, not tokens, but a short token can be guessed from
// its digest).
api::TokenStore load_tokens_file(const std::filesystem::path& file,
                                 std::vector<std::string>& warnings);

}  // namespace cellvisor::server

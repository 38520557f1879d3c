// Whole-file reads and atomic writes. Nothing a user made is lost: a write goes to a temporary
// file beside the target, is fsync'ed, then renamed over the target (rename is atomic on POSIX),
// and the folder is fsync'ed so the rename itself survives a crash.
#pragma once

#include <string>

namespace dd {

// The file's bytes; throws dd::Error naming the file when it cannot be opened or read.
std::string read_file(const std::string& path);

// Replaces `path` with `bytes` atomically; throws dd::Error naming the file on any failure, and
// leaves any previous version of the file untouched in that case.
void write_file_atomic(const std::string& path, const std::string& bytes);

// Creates the folder `path` and its parents unless they exist; throws dd::Error naming the path
// when it is empty, names something that is not a folder, or cannot be created.
void make_folder(const std::string& path);

// Appends `text` to the file at `path` (created when missing); throws dd::Error naming the file
// when it cannot be opened or written, e.g. on a full disk.
void append_file(const std::string& path, const std::string& text);

}  // namespace dd

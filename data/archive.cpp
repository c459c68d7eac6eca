#include "data/archive.h"

#include <archive.h>
#include <archive_entry.h>
#include <fmt/format.h>

#include <ctime>
#include <utility>

#include "runtime/error.h"

namespace endodepth::data {

namespace {
constexpr std::size_t kReadBlock = 1 << 20;  // libarchive's read block for files
}  // namespace

// ------------------------------------------------------------------------------------------------ reader
ArchiveReader::ArchiveReader(const fs::path& path, std::string what) : path_(path), what_(std::move(what)) {
  requireFile(path_, what_);
  a_ = archive_read_new();
  if (a_ == nullptr) throw Error(fmt::format("{} {}: libarchive could not start", what_, path_.string()));
  archive_read_support_filter_all(a_);
  archive_read_support_format_all(a_);
  if (archive_read_open_filename(a_, path_.c_str(), kReadBlock) != ARCHIVE_OK) fail("cannot open it");
}

ArchiveReader::~ArchiveReader() {
  if (a_ != nullptr) archive_read_free(a_);
}

void ArchiveReader::fail(const std::string& doing) const {
  const char* why = a_ != nullptr ? archive_error_string(a_) : nullptr;
  throw Error(fmt::format("{} {}: {}{}{}", what_, path_.string(), doing,
                          name_.empty() ? std::string() : fmt::format(" (member {})", name_),
                          why != nullptr ? fmt::format(": {}", why) : std::string()));
}

bool ArchiveReader::next() {
  for (;;) {
    archive_entry* e = nullptr;
    const int rc = archive_read_next_header(a_, &e);
    if (rc == ARCHIVE_EOF) {
      name_.clear();
      size_ = -1;
      return false;
    }
    if (rc < ARCHIVE_WARN) fail("corrupt or truncated archive");
    if (archive_entry_filetype(e) != AE_IFREG) continue;
    const char* n = archive_entry_pathname(e);
    name_ = n != nullptr ? n : "";
    size_ = archive_entry_size_is_set(e) != 0 ? archive_entry_size(e) : -1;
    read_ = false;
    return true;
  }
}

std::string ArchiveReader::read() {
  if (name_.empty())
    throw Error(fmt::format("{} {}: read() without a current member", what_, path_.string()));
  if (read_) throw Error(fmt::format("{} {}: member {} read twice", what_, path_.string(), name_));
  read_ = true;
  std::string out;
  if (size_ > 0) out.reserve(static_cast<std::size_t>(size_));
  char buf[1 << 16];
  for (;;) {
    const la_ssize_t n = archive_read_data(a_, buf, sizeof buf);
    if (n < 0) fail("corrupt or truncated member");
    if (n == 0) break;
    out.append(buf, static_cast<std::size_t>(n));
  }
  if (size_ >= 0 && static_cast<std::int64_t>(out.size()) != size_) {
    fail(fmt::format("the member holds {} of its {} bytes", out.size(), size_));
  }
  return out;
}

// ------------------------------------------------------------------------------------------------ writer
ArchiveWriter::ArchiveWriter(fs::path dest) : dest_(std::move(dest)), tmp_(tempSibling(dest_)) {
  a_ = archive_write_new();
  if (a_ == nullptr) throw Error(fmt::format("cannot write {}: libarchive could not start", dest_.string()));
  if (archive_write_add_filter_gzip(a_) != ARCHIVE_OK ||
      archive_write_set_format_pax_restricted(a_) != ARCHIVE_OK ||
      archive_write_open_filename(a_, tmp_.c_str()) != ARCHIVE_OK) {
    fail("cannot open it");
  }
}

ArchiveWriter::~ArchiveWriter() {
  if (a_ != nullptr) {
    archive_write_free(a_);  // also closes; the half-written temporary is removed below
    std::error_code ec;
    fs::remove(tmp_, ec);
  }
}

void ArchiveWriter::fail(const std::string& doing) const {
  const char* why = a_ != nullptr ? archive_error_string(a_) : nullptr;
  throw Error(fmt::format("cannot write {}: {}{}", dest_.string(), doing,
                          why != nullptr ? fmt::format(": {}", why) : std::string()));
}

void ArchiveWriter::add(const std::string& name, std::string_view bytes) {
  if (a_ == nullptr) throw Error(fmt::format("cannot write {}: add() after close()", dest_.string()));
  archive_entry* e = archive_entry_new();
  archive_entry_set_pathname(e, name.c_str());
  archive_entry_set_size(e, static_cast<la_int64_t>(bytes.size()));
  archive_entry_set_filetype(e, AE_IFREG);
  archive_entry_set_perm(e, 0644);
  archive_entry_set_mtime(e, std::time(nullptr), 0);
  const int rc = archive_write_header(a_, e);
  archive_entry_free(e);
  if (rc != ARCHIVE_OK) fail(fmt::format("cannot add {}", name));
  if (!bytes.empty() &&
      archive_write_data(a_, bytes.data(), bytes.size()) != static_cast<la_ssize_t>(bytes.size())) {
    fail(fmt::format("cannot write the data of {}", name));
  }
  ++members_;
}

void ArchiveWriter::close() {
  if (a_ == nullptr) return;
  if (archive_write_close(a_) != ARCHIVE_OK) fail("cannot finish it");
  archive_write_free(a_);
  a_ = nullptr;
  std::error_code ec;
  fs::rename(tmp_, dest_, ec);
  if (ec) {
    fs::remove(tmp_, ec);
    throw Error(fmt::format("cannot write {}: rename from {} failed", dest_.string(), tmp_.string()));
  }
}

}  // namespace endodepth::data

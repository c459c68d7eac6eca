// Archives member by member, on libarchive: the SCARED sequences' frame_data.tar.gz and scene_points.tar.gz.
//
//   ArchiveReader a("scene_points.tar.gz", "SCARED point maps");
//   while (a.next()) { if (want(a.memberName())) use(a.read()); }   // members not read are skipped
//
//   ArchiveWriter w("frame_data.tar.gz");   // gzip-compressed POSIX tar, written to a temporary sibling
//   w.add("frame_data/frame_data000000.json", text);
//   w.close();                              // renamed into place; without close() nothing is left
//
// The reader takes any format and compression libarchive knows (tar, pax, zip; gzip, bzip2, xz, zstd). Only
// regular files are members; folders and links are passed over. A member is decompressed only when read(),
// so walking a multi-gigabyte archive for one member costs its decompression up to that member, not its
// decoding. Errors name the archive, the member and libarchive's words.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "data/fs.h"

struct archive;

namespace endodepth::data {

class ArchiveReader {
 public:
  // Opens `path`; `what` names it in messages ("SCARED point maps"). Throws when it is missing or not an
  // archive.
  ArchiveReader(const fs::path& path, std::string what);
  ~ArchiveReader();
  ArchiveReader(const ArchiveReader&) = delete;
  ArchiveReader& operator=(const ArchiveReader&) = delete;

  // Moves to the next regular-file member; false after the last. Throws on a corrupt or truncated archive.
  bool next();
  const std::string& memberName() const { return name_; }  // the path inside the archive
  std::int64_t memberSize() const { return size_; }        // bytes; -1 when the archive does not say
  // The current member's bytes; once per member. Throws on a corrupt or truncated member.
  std::string read();
  const fs::path& path() const { return path_; }

 private:
  [[noreturn]] void fail(const std::string& doing) const;
  fs::path path_;
  std::string what_, name_;
  std::int64_t size_ = -1;
  bool read_ = false;
  struct archive* a_ = nullptr;
};

class ArchiveWriter {
 public:
  // A gzip-compressed POSIX (pax) tar at `dest`, written to a temporary sibling until close().
  explicit ArchiveWriter(fs::path dest);
  ~ArchiveWriter();  // without close(): the temporary is removed
  ArchiveWriter(const ArchiveWriter&) = delete;
  ArchiveWriter& operator=(const ArchiveWriter&) = delete;
  void add(const std::string& name, std::string_view bytes);  // a regular file, mode 0644
  void close();                                               // finishes the archive and renames it
  int members() const { return members_; }

 private:
  [[noreturn]] void fail(const std::string& doing) const;
  fs::path dest_, tmp_;
  struct archive* a_ = nullptr;
  int members_ = 0;
};

}  // namespace endodepth::data

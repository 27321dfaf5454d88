// A decoded-volume cache: a compressed CT (.inv3, .nii.gz, gzip NRRD or
// MetaImage, a DICOM series folder) is decoded once and its voxels kept as
// one raw file, so the next load costs one read at disk speed instead of an
// inflate and a parse. The cache is I/O policy at the edge; the loaders in
// volume_io.h stay as they are.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

#include "core/result.h"
#include "ct/volume.h"

namespace station::ct {

struct VolumeCacheOptions {
  // Where the entries live (the server uses DATA/cache/ct); created on the
  // first write. One entry per source path, named by a hash of that path.
  std::filesystem::path folder;
  // The cache's bound: after a write, the least recently used entries
  // beyond these are removed (the newest is always kept; a volume bigger
  // than max_bytes on its own is not cached).
  std::uint64_t max_bytes = std::uint64_t{2} << 30;
  int max_entries = 4;

  core::Status Validate() const;
};

enum class CacheOutcome {
  kHit,          // read from the cache
  kWritten,      // not cached yet: decoded from the source and written
  kRewritten,    // the entry was stale or unreadable: decoded and written again
  kNotCached,    // the source loads at disk speed already (uncompressed file)
  kUnavailable,  // decoded from the source; the cache could not be written
};
const char* CacheOutcomeName(CacheOutcome outcome);

struct CachedVolume {
  Volume volume;
  CacheOutcome outcome;
  // Why an entry was rewritten or could not be written (empty otherwise).
  std::string detail;
};

// True when `source` costs more to load than its raw voxels: a DICOM series
// folder, .inv3, .nii.gz, a .nrrd/.nhdr whose encoding is compressed, a
// .mha/.mhd with CompressedData = True.
bool WorthCaching(const std::filesystem::path& source);

// The key an entry must carry to be used for `source`: the canonical path,
// size and modification time of the file (of every file, for a folder) and
// the loader version, so an edited source or a changed loader is a miss.
// Error: the source cannot be examined.
core::Result<std::string> CacheKey(const std::filesystem::path& source);

// Loads `source` through the cache: a valid entry (same key, sizes and
// checksum) is read; anything else falls back to LoadVolume(source) and
// writes the entry atomically (temporary file renamed into place, mode
// 0600). A cache that cannot be read or written never fails the load: it
// logs a warning and returns the decoded volume. Errors are LoadVolume's.
// Safe to call from several processes on one folder (last writer wins).
core::Result<CachedVolume> LoadVolumeCached(const std::filesystem::path& source,
                                            const VolumeCacheOptions& options);

// The entry file LoadVolumeCached uses for `source` (for tests and tools).
std::filesystem::path CacheEntryPath(const std::filesystem::path& source,
                                     const VolumeCacheOptions& options);

}  // namespace station::ct

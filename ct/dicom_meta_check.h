// A check of a DICOM file's File Meta Information group before GDCM reads it.
#pragma once

#include <cstdint>
#include <string_view>

#include "core/result.h"

namespace station::ct {

// How many leading bytes of a file CheckFileMetaGroup needs at most.
inline constexpr std::size_t kFileMetaHeadBytes = 64 * 1024;

// Walks the group (0002,xxxx) elements at the start of a file (after the
// 128-byte preamble and "DICM" when present) as GDCM 3.0's reader does and
// refuses what sends that reader into one of its `assert(0 && "Should not
// happen")` (gdcmFileMetaInformation.cxx; Debian builds GDCM with
// assertions, so they abort the process): a value that runs past the end of
// the file, an undefined length, a sequence, an unknown VR, or a file that
// ends inside the group. `head` is the file's first bytes (up to
// kFileMetaHeadBytes, all of them for a smaller file) and `file_size` its
// size. Files without a meta group pass (GDCM reads their data set
// directly). The error says what is wrong, without the file name.
core::Status CheckFileMetaGroup(std::string_view head, std::uint64_t file_size);

}  // namespace station::ct

// File Meta Information (DICOM PS3.10 7.1): explicit VR little endian by the
// standard; GDCM also reads an implicit one (old GE files), so both are walked.
#include "ct/dicom_meta_check.h"

#include <gdcmVR.h>

#include <cstring>
#include <string>

namespace station::ct {

namespace {

using core::Fail;

std::uint32_t U32(std::string_view bytes, std::size_t at) {
  std::uint32_t v = 0;
  std::memcpy(&v, bytes.data() + at, 4);
  return v;  // little endian, as the hosts the station runs on
}

std::uint16_t U16(std::string_view bytes, std::size_t at) {
  std::uint16_t v = 0;
  std::memcpy(&v, bytes.data() + at, 2);
  return v;
}

std::string Offset(std::uint64_t at) { return " at byte " + std::to_string(at); }

// Why the value of the element whose header starts at `at` (and ends at
// `value_at`) cannot be read, or empty when it can.
std::string ValueProblem(std::uint32_t length, std::uint64_t value_at, std::uint64_t file_size,
                         std::uint64_t at) {
  if (length == 0xffffffffu) return "undefined length" + Offset(at);
  if (value_at + length > file_size) {
    return "element length " + std::to_string(length) + Offset(at) + " runs past the end of the " +
           std::to_string(file_size) + "-byte file";
  }
  return {};
}

}  // namespace

core::Status CheckFileMetaGroup(std::string_view head, std::uint64_t file_size) {
  const bool preamble = head.size() >= 132 && head.substr(128, 4) == "DICM";
  std::uint64_t at = preamble ? 132 : 0;
  if (file_size < at + 6 || head.size() < at + 6) {
    if (preamble) return Fail("file ends after the DICM prefix");
    return core::OkStatus();  // too short for GDCM to take as DICOM at all
  }
  if (U16(head, at) != 0x0002) return core::OkStatus();
  // GDCM decides once, from the first element, whether the group is explicit.
  const bool is_explicit = gdcm::VR::IsValid(head.data() + at + 4);
  const std::string bad = "malformed file meta information (group 0002): ";
  for (;;) {
    // GDCM reads the next tag unconditionally: the file must hold one.
    if (at + 4 > file_size) return Fail(bad + "the file ends inside the group");
    if (at + 12 > head.size() && head.size() < file_size) {
      return Fail(bad + "longer than " + std::to_string(kFileMetaHeadBytes) + " bytes");
    }
    if (U16(head, at) != 0x0002) return core::OkStatus();  // the data set starts here
    if (at + 8 > file_size) return Fail(bad + "the file ends inside an element header");
    std::uint32_t length = 0;
    std::uint64_t value_at = at + 8;
    if (is_explicit) {
      const gdcm::VR::VRType vr = gdcm::VR::GetVRTypeFromFile(head.data() + at + 4);
      if (vr == gdcm::VR::INVALID || vr == gdcm::VR::VR_END) {
        return Fail(bad + "unknown VR" + Offset(at + 4));
      }
      if (vr == gdcm::VR::SQ) return Fail(bad + "a sequence" + Offset(at));
      if (vr & gdcm::VR::VL32) {
        if (at + 12 > file_size) return Fail(bad + "the file ends inside an element header");
        length = U32(head, at + 8);
        value_at = at + 12;
      } else {
        length = U16(head, at + 6);
      }
    } else {
      length = U32(head, at + 4);
    }
    const std::string problem = ValueProblem(length, value_at, file_size, at);
    if (!problem.empty()) return Fail(bad + problem);
    at = value_at + length;
  }
}

}  // namespace station::ct

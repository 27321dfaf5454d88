// LoadVolume's dispatch by path, and the atomic file writer shared by writers.
#include "ct/volume_io.h"

#include <algorithm>
#include <cctype>
#include <fstream>
#include <system_error>

#include "ct/dicom_io.h"

namespace station::ct {

namespace fs = std::filesystem;
using core::Fail;

core::Result<Volume> LoadVolume(const fs::path& path) {
  std::error_code ec;
  const auto status = fs::status(path, ec);
  if (ec || !fs::exists(status)) return Fail(path.string() + ": no such file or folder");
  if (fs::is_directory(status)) return LoadDicomSeries(path);
  std::string name = path.filename().string();
  std::transform(name.begin(), name.end(), name.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  auto ends_with = [&](std::string_view suffix) { return name.ends_with(suffix); };
  if (ends_with(".nii") || ends_with(".nii.gz")) return LoadNifti(path);
  if (ends_with(".nrrd") || ends_with(".nhdr")) return LoadNrrd(path);
  if (ends_with(".mha") || ends_with(".mhd")) return LoadMetaImage(path);
  if (ends_with(".inv3")) return LoadInv3(path);
  if (ends_with(".dcm")) {
    return Fail(path.string() +
                ": a single DICOM file; pass the folder holding the whole CT series");
  }
  return Fail(path.string() +
              ": unknown volume format (expected a DICOM folder, .nii, .nii.gz, .nrrd, .nhdr, "
              ".mha, .mhd or .inv3)");
}

core::Status WriteFileAtomically(const fs::path& path, std::string_view bytes) {
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return Fail(path.string() + ": folder does not exist");
  const fs::path tmp = dir / (std::string(".") + path.filename().string() + ".tmp");
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return Fail(path.string() + ": cannot create " + tmp.string());
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) {
      out.close();
      fs::remove(tmp, ec);
      return Fail(path.string() + ": write failed (disk full?)");
    }
  }
  fs::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    return Fail(path.string() + ": cannot rename temporary file: " + ec.message());
  }
  return core::OkStatus();
}

}  // namespace station::ct

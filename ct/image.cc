// PGM (netpbm P5) encoding and decoding.
#include "ct/image.h"

#include <fstream>
#include <iterator>
#include <sstream>

namespace station::ct {

std::string EncodePgm(const Image8& image) {
  std::string out = std::string("P5\n") + std::to_string(image.width) + " " +
                    std::to_string(image.height) + "\n255\n";
  out.append(image.pixels.begin(), image.pixels.end());
  return out;
}

core::Result<Image8> ReadPgm(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return core::Fail(path.string() + ": cannot open");
  std::string magic;
  int width = 0;
  int height = 0;
  int maxval = 0;
  in >> magic >> width >> height >> maxval;
  if (magic != "P5" || width <= 0 || height <= 0 || width > 16384 || height > 16384 ||
      maxval != 255) {
    return core::Fail(path.string() + ": not an 8-bit binary PGM");
  }
  in.get();  // the single whitespace after maxval
  Image8 image(width, height);
  in.read(reinterpret_cast<char*>(image.pixels.data()),
          static_cast<std::streamsize>(image.pixels.size()));
  if (in.gcount() != static_cast<std::streamsize>(image.pixels.size())) {
    return core::Fail(path.string() + ": truncated PGM");
  }
  return image;
}

}  // namespace station::ct

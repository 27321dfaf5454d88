// TurboJPEG wrappers (tjCompress2 / tjDecompress2, libjpeg-turbo 2.x API).
#include "ct/jpeg.h"

#include <turbojpeg.h>

#include <memory>

namespace station::ct {

namespace {

struct TjCloser {
  void operator()(void* handle) const { tjDestroy(handle); }
};

// One compressor per thread: creating one costs more than encoding a preview.
tjhandle ThreadCompressor() {
  thread_local std::unique_ptr<void, TjCloser> handle(tjInitCompress());
  return handle.get();
}

}  // namespace

core::Result<std::string> EncodeJpeg(const Image8& image, int quality) {
  if (image.width <= 0 || image.height <= 0 ||
      image.pixels.size() != static_cast<std::size_t>(image.width) * image.height) {
    return core::Fail("JPEG encode: empty or inconsistent image");
  }
  if (quality < 1 || quality > 100) return core::Fail("JPEG encode: quality must be 1..100");
  tjhandle handle = ThreadCompressor();
  if (handle == nullptr) return core::Fail("JPEG encode: cannot initialise libjpeg-turbo");
  unsigned char* buffer = nullptr;
  unsigned long size = 0;
  const int rc = tjCompress2(handle, image.pixels.data(), image.width, 0, image.height, TJPF_GRAY,
                             &buffer, &size, TJSAMP_GRAY, quality, TJFLAG_FASTDCT);
  std::unique_ptr<unsigned char, void (*)(unsigned char*)> owned(buffer, tjFree);
  if (rc != 0) return core::Fail(std::string("JPEG encode: ") + tjGetErrorStr2(handle));
  return std::string(reinterpret_cast<const char*>(buffer), size);
}

core::Result<Image8> DecodeJpeg(std::string_view jpeg) {
  std::unique_ptr<void, TjCloser> handle(tjInitDecompress());
  if (!handle) return core::Fail("JPEG decode: cannot initialise libjpeg-turbo");
  int width = 0;
  int height = 0;
  int subsampling = 0;
  int colorspace = 0;
  auto* data = reinterpret_cast<const unsigned char*>(jpeg.data());
  if (tjDecompressHeader3(handle.get(), data, static_cast<unsigned long>(jpeg.size()), &width,
                          &height, &subsampling, &colorspace) != 0 ||
      width <= 0 || height <= 0 || width > 16384 || height > 16384) {
    return core::Fail("JPEG decode: not a JPEG image");
  }
  Image8 image(width, height);
  if (tjDecompress2(handle.get(), data, static_cast<unsigned long>(jpeg.size()),
                    image.pixels.data(), width, 0, height, TJPF_GRAY, 0) != 0) {
    return core::Fail(std::string("JPEG decode: ") + tjGetErrorStr2(handle.get()));
  }
  return image;
}

}  // namespace station::ct

// Reads the calibration card beside a calibration file.
#include "server/app/calibration_card.h"

#include "core/io/file_io.h"

namespace station::server::app {

namespace fs = std::filesystem;

fs::path CardPathFor(const fs::path& calibration_path) {
  fs::path card = calibration_path;
  card.replace_extension(".card.json");
  return card;
}

core::Result<nlohmann::json> LoadCardBeside(const fs::path& calibration_path) {
  const fs::path path = CardPathFor(calibration_path);
  std::error_code ec;
  if (!fs::exists(path, ec)) return nlohmann::json();
  auto text = core::ReadTextFile(path, size_t{1} << 20);
  if (!text.ok()) return text.error();
  auto card = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (card.is_discarded() || !card.is_object()) {
    return core::Fail(path.string() + ": not a JSON object (a calibration card was expected)");
  }
  const auto version = card.find("card_version");
  if (version == card.end() || !version->is_number_integer() || version->get<int>() != 1) {
    return core::Fail(path.string() + ": \"card_version\" must be 1");
  }
  return card;
}

}  // namespace station::server::app

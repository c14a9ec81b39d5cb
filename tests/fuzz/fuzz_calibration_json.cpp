// Fuzz target: calibration uploads (POST /v1/buildings/{id}/calibrations) as the API decodes them
// (server/codec/api_json.cpp), for a building with four levels; whatever the decoder accepts is fitted,
// and a fit must either succeed with finite figures or name its error.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <string>
#include <vector>

#include "engine/characteristic.hpp"
#include "server/codec/api_json.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const wikaf::app::BuildingRecord building = [] {
    wikaf::app::BuildingRecord b;
    b.id = "b_fuzz";
    b.name = "fuzz";
    b.levels = {{-1, "UG", -3.2}, {0, "EG", 0.0}, {1, "OG1", 3.7}, {2, "OG2", 7.1}};
    return b;
  }();
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<wikaf::engine::CalibrationReading> readings;
  wikaf::engine::CharacteristicOptions options;
  std::string readings_json;
  const auto error = wikaf::app::decode_calibration_request(text, building, readings, options, readings_json);
  if (error) {
    if (error->text().empty()) std::abort();  // every error names what is wrong
    return 0;
  }
  for (const auto& r : readings)
    if (!std::isfinite(r.height_m) || !std::isfinite(r.pressure_hpa))
      std::abort();  // the decoder let a non-number through
  const wikaf::engine::CharacteristicResult fit =
      wikaf::engine::fit_characteristic(std::span<const wikaf::engine::CalibrationReading>(readings), options);
  if (fit.ok()) {
    const auto& c = fit.fit.characteristic;
    for (int i = 0; i < 3; ++i)
      if (!std::isfinite(c.coefficients[i])) std::abort();
    if (!std::isfinite(c.residual_rms_hpa) || !std::isfinite(c.sigma0_hpa)) std::abort();
    (void)wikaf::app::encode_characteristic(wikaf::app::characteristic_record(c));
  } else if (fit.message.empty()) {
    std::abort();
  }
  return 0;
}

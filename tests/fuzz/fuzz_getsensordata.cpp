// Fuzz target: GetSensorData logs (wikaf eval LOG), through the parser and the phone adapter.
#include <cstdint>
#include <string_view>

#include "clients/import/getsensordata.hpp"
#include "clients/import/phone_adapter.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const wikaf::import::SensorLog log = wikaf::import::parse_getsensordata(text);
  (void)wikaf::import::adapt_phone_log(log, {});
  return 0;
}

// Fuzz target: epoch JSON (a single object, an array, or JSON lines) as clients upload it. Every
// decoded epoch also goes through an engine session, so that whatever the decoder accepts, the
// engine must survive.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "engine/session.hpp"
#include "server/json_codec.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<wikaf::engine::Epoch> epochs;
  const auto error = wikaf::app::decode_epochs(text, epochs);
  if (error && error->text().empty()) std::abort();  // every error names what is wrong
  static const wikaf::engine::PassThroughPrefilter prefilter;
  wikaf::engine::Session session({}, prefilter);
  for (const wikaf::engine::Epoch& e : epochs) {
    const wikaf::engine::Estimate est = session.process(e);
    if (est.valid && !(std::isfinite(est.y_east_m) && std::isfinite(est.sigma_m))) std::abort();
    (void)wikaf::app::encode_estimate(est, true);
  }
  return 0;
}

// Fuzz target: epoch JSON (a single object, an array, or JSON lines) as clients upload it. Every
// decoded epoch also goes through an engine session, so that whatever the decoder accepts, the
// engine must survive. The decoders' fast path must give the reference's (nlohmann DOM's) answer:
// the same error, the same epochs, the same stored texts.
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
  {
    std::vector<wikaf::engine::Epoch> ref;
    std::vector<std::string> texts, ref_texts;
    std::vector<wikaf::engine::Epoch> again;
    const auto e1 = wikaf::app::decode_epochs(text, again, &texts);
    const auto e2 = wikaf::app::reference::decode_epochs(text, ref, &ref_texts);
    if (bool(e1) != bool(e2) || (e1 && (e1->text() != e2->text() || e1->out_of_range != e2->out_of_range))) std::abort();
    if (again.size() != ref.size() || texts != ref_texts) std::abort();
    for (std::size_t i = 0; i < ref.size(); ++i)
      if (wikaf::app::encode_epoch(again[i]) != wikaf::app::encode_epoch(ref[i])) std::abort();
    wikaf::app::ClientMessage m1, m2;
    const bool ok1 = wikaf::app::decode_client_message(text, m1), ok2 = wikaf::app::reference::decode_client_message(text, m2);
    if (ok1 != ok2 || m1.type != m2.type || m1.key != m2.key || m1.session_id != m2.session_id ||
        m1.explain != m2.explain || m1.has_epoch != m2.has_epoch || bool(m1.epoch_error) != bool(m2.epoch_error) ||
        (m1.epoch_error && m1.epoch_error->text() != m2.epoch_error->text()) || m1.epochs.size() != m2.epochs.size())
      std::abort();
    for (std::size_t i = 0; i < m1.epochs.size(); ++i)
      if (wikaf::app::encode_epoch(m1.epochs[i]) != wikaf::app::encode_epoch(m2.epochs[i])) std::abort();
  }
  static const wikaf::engine::PassThroughPrefilter prefilter;
  wikaf::engine::Session session({}, prefilter);
  for (const wikaf::engine::Epoch& e : epochs) {
    const wikaf::engine::Estimate est = session.process(e);
    if (est.valid && !(std::isfinite(est.y_east_m) && std::isfinite(est.sigma_m))) std::abort();
    (void)wikaf::app::encode_estimate(est, true);
  }
  return 0;
}

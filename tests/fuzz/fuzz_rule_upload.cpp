// Fuzz target: rule-base uploads (POST /v1/rules and /v1/rules/check) as the service takes them:
// the upload decoded (server/codec/api_json.cpp), then our validation (server/app/rule_bases.cpp: names,
// sizes, no CLIPS function that reaches outside the process). In a build with CLIPS, a candidate
// that passes the validation is loaded by the CLIPS bridge from a temporary directory, which must
// either load or name its errors: the loader behind our validation.
#include <stdlib.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "server/codec/api_json.hpp"
#include "server/app/rule_bases.hpp"
#ifdef WIKAF_HAVE_CLIPS
#include "engine/clips/clips_prefilter.hpp"
#endif

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  wikaf::app::RuleBaseUpload upload;
  if (const auto error = wikaf::app::decode_rule_upload(text, upload)) {
    if (error->text().empty()) std::abort();  // every error names what is wrong
    return 0;
  }
  const auto problems = wikaf::app::validate_rule_upload(upload);
  for (const auto& p : problems)
    if (p.empty()) std::abort();
  if (!problems.empty()) return 0;
  for (const auto& f : upload.files)  // what passed: plain names only
    if (f.name.find('/') != std::string::npos || f.name.find("..") == 0) std::abort();
#ifdef WIKAF_HAVE_CLIPS
  namespace fs = std::filesystem;
  static const fs::path dir = [] {
    std::string templ = (fs::temp_directory_path() / "wikaf-fuzz-rules-XXXXXX").string();
    return fs::path(::mkdtemp(templ.data()) ? templ : "/tmp");
  }();
  for (const auto& e : fs::directory_iterator(dir)) fs::remove_all(e.path());
  std::ofstream order(dir / "load-order.txt");
  for (const auto& f : upload.files) {
    std::ofstream(dir / f.name, std::ios::binary) << f.text;
    order << f.name << "\n";
  }
  order.close();
  const auto loaded = wikaf::clips::ClipsPrefilter::load(dir);
  if (!loaded.ok() && loaded.error_text().empty()) std::abort();  // a failed load names its errors
#endif
  return 0;
}

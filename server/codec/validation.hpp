#pragma once
// One validation idiom for every JSON document the service reads (the wire format's epochs, the
// API's own messages, the knowledge base's scenario tests): a Checker collects the first error as
// a DecodeError whose field is the value's path ("gnss[0].lat_deg", "levels[2].ordinal") and whose
// message says what is wrong ("is required", "must be a number", "must be within [lo, hi]",
// "unknown field"); out_of_range tells 422 (well-formed but out of range) from 400. Included by
// server/codec's .cpp files and the rules check only: it brings nlohmann_json.
#include <climits>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <optional>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "server/codec/decode_error.hpp"

namespace wikaf::app::validation {

/// Where a value sits, turned into text only when an error names it: "", "[3].", "line 2: ",
/// "[3].gnss[0].", "steps.". Building these eagerly cost an allocation per reading.
struct Where {
  long batch_index = -1;         ///< "[i]." (an element of a batch)
  long line = -1;                ///< "line n: " (JSON lines)
  std::string prefix;            ///< a path written out ("origin.", "levels[2].")
  const char* member = nullptr;  ///< "gnss", "steps", ...
  long element = -1;             ///< "[i]" of the member's array

  Where in(const char* m, long e = -1) const {
    Where w = *this;
    w.member = m;
    w.element = e;
    return w;
  }
  std::string str() const {
    std::string s;
    if (line >= 0) s += "line " + std::to_string(line) + ": ";
    if (batch_index >= 0) s += "[" + std::to_string(batch_index) + "].";
    s += prefix;
    if (member) {
      s += member;
      if (element >= 0) s += "[" + std::to_string(element) + "]";
      s += '.';
    }
    return s;
  }
};

// The checker reads nlohmann's DOM or the epoch decoder's fast-path FlatNode (json_codec.cpp, found
// by argument-dependent lookup) through these few calls: member lookup, array element, number
// values, keys.
inline const nlohmann::json* member(const nlohmann::json& j, const char* key) {
  auto it = j.find(key);
  return it == j.end() ? nullptr : &*it;
}
inline const nlohmann::json& element(const nlohmann::json& j, std::size_t i) { return j[i]; }
inline double number_value(const nlohmann::json& j) { return j.get<double>(); }
/// An integer value; one above the range of long long (an unsigned JSON integer) is
/// LLONG_MAX, so that it fails every range check instead of wrapping around to a negative one.
inline long long integer_value(const nlohmann::json& j) {
  if (j.is_number_unsigned() && j.get<std::uint64_t>() > static_cast<std::uint64_t>(LLONG_MAX)) return LLONG_MAX;
  return j.get<long long>();
}
/// The first key of the object that is not among `known`, if any.
template <std::size_t N>
std::optional<std::string> unknown_key(const nlohmann::json& j, const char* const (&known)[N]) {
  for (auto it = j.begin(); it != j.end(); ++it) {
    bool ok = false;
    for (const char* k : known) ok = ok || it.key() == k;
    if (!ok) return it.key();
  }
  return std::nullopt;
}

struct Checker {
  std::optional<DecodeError> error;

  bool fail(std::string field, const std::string& message, bool range = false) {
    if (!error) error = DecodeError{std::move(field), message, range};
    return false;
  }
  bool fail(const Where& w, const char* key, const std::string& message, bool range = false) {
    if (!error) error = DecodeError{w.str() + key, message, range};
    return false;
  }

  template <class J>
  bool number(const J& obj, const char* key, const Where& w, double& out, bool required, double lo, double hi) {
    const J* m = member(obj, key);
    if (!m || m->is_null()) {
      if (required) return fail(w, key, "is required");
      return false;
    }
    if (!m->is_number()) return fail(w, key, "must be a number");
    const double v = number_value(*m);
    if (!std::isfinite(v)) return fail(w, key, "must be finite", true);
    if (v < lo || v > hi) {
      std::ostringstream msg;
      msg << "must be within [" << lo << ", " << hi << "]";
      return fail(w, key, msg.str(), true);
    }
    out = v;
    return true;
  }

  template <class J>
  bool integer(const J& obj, const char* key, const Where& w, long long& out, bool required, long long lo,
               long long hi) {
    const J* m = member(obj, key);
    if (!m || m->is_null()) {
      if (required) return fail(w, key, "is required");
      return false;
    }
    if (!m->is_number_integer()) return fail(w, key, "must be an integer");
    const long long v = integer_value(*m);
    if (v < lo || v > hi)
      return fail(w, key, "must be within [" + std::to_string(lo) + ", " + std::to_string(hi) + "]", true);
    out = v;
    return true;
  }

  template <class J>
  std::optional<double> opt_number(const J& obj, const char* key, const Where& w, double lo, double hi) {
    double v;
    if (number(obj, key, w, v, false, lo, hi)) return v;
    return std::nullopt;
  }

  /// Refuses a member of the object that is not among known ("unknown field").
  bool only(const nlohmann::json& obj, const Where& w, std::initializer_list<const char*> known) {
    for (auto it = obj.begin(); it != obj.end(); ++it) {
      bool ok = false;
      for (const char* k : known) ok = ok || it.key() == k;
      if (!ok) return fail(w.str() + it.key(), "unknown field");
    }
    return true;
  }
  /// Refuses a member of the object that is not among known ("unknown field").
  template <class J, std::size_t N>
  bool only(const J& obj, const Where& w, const char* const (&known)[N]) {
    if (auto k = unknown_key(obj, known)) return fail(w.str() + *k, "unknown field");
    return true;
  }
};

}  // namespace wikaf::app::validation

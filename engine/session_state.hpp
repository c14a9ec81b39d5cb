#pragma once
// A session's complete state as a byte string (a checkpoint) and back: the filter (x, P, the
// layout), the local frame, the session knowledge the prefilter reads, the GNSS updater's
// gap-escape memory, the augmented noise, the floor tracker, the state bounds, the smoother's
// history (when kept), segment and resets. Restored into a Session made with the same options,
// it continues exactly as the session it was taken from (every later estimate bit for bit).
// Pure: no I/O.
//
// Not in the bytes: the options (the restoring session brings its own; the bytes carry a hash of
// them and a session with other options refuses them) and the prefilter (the caller sets the one
// in force, Session::set_prefilter).
//
// Layout (integers little-endian, doubles as their IEEE-754 bits):
//   "WKSS" | u32 format version | u64 options hash | u64 body length | body | u64 FNV-1a of all before
// A blob of another format version, another options hash, a wrong length, a bad checksum, or a
// body that does not parse or holds values the session could not run with is refused with an
// error, and the session is left unchanged.
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "engine/session.hpp"

namespace wikaf::engine {

/// The format of encode_session_state's bytes; a change of the bytes' layout increments it.
inline constexpr int kSessionStateFormatVersion = 2;

/// A hash (FNV-1a, 64 bits) of every field of the options, the same on every run and build.
std::uint64_t session_options_hash(const SessionOptions& options);

/// The session's state as bytes (format kSessionStateFormatVersion).
std::string encode_session_state(const Session& session);

/// Restores the state into `session` (made with the options the bytes were taken with; its
/// prefilter stays). false with error, and the session unchanged, when the bytes are refused.
bool decode_session_state(std::string_view bytes, Session& session, std::string& error);

/// The format version written in the bytes' header; nullopt if they do not start with one.
std::optional<int> session_state_format_version(std::string_view bytes);

}  // namespace wikaf::engine

#pragma once
// Small self-contained crypto helpers for the API keys: SHA-256 (FIPS 180-4), random bytes from the
// kernel (getrandom), constant-time comparison and hex encoding. No third-party library.
#include <array>
#include <cstdint>
#include <string>
#include <string_view>

namespace wikaf::app {

/// SHA-256 of the bytes of text, as 32 raw bytes.
std::array<std::uint8_t, 32> sha256(std::string_view text);
/// SHA-256 as 64 lower-case hex digits.
std::string sha256_hex(std::string_view text);
/// n random bytes from the kernel's CSPRNG (getrandom); throws std::runtime_error on failure.
std::string random_bytes(std::size_t n);
/// Lower-case hex of the bytes.
std::string to_hex(std::string_view bytes);
/// Equal length and equal bytes, in time that depends on the length only.
bool constant_time_equal(std::string_view a, std::string_view b);

}  // namespace wikaf::app

#pragma once
// Crypto helpers for the API keys, over OpenSSL's libcrypto (the only file that includes
// <openssl/...> is crypto.cpp): SHA-256, random bytes from OpenSSL's CSPRNG, constant-time
// comparison (CRYPTO_memcmp) and hex encoding.
#include <array>
#include <cstdint>
#include <string>
#include <string_view>

namespace wikaf::app {

/// SHA-256 of the bytes of text, as 32 raw bytes.
std::array<std::uint8_t, 32> sha256(std::string_view text);
/// SHA-256 as 64 lower-case hex digits.
std::string sha256_hex(std::string_view text);
/// n random bytes from OpenSSL's CSPRNG (RAND_bytes); throws std::runtime_error on failure.
std::string random_bytes(std::size_t n);
/// Lower-case hex of the bytes.
std::string to_hex(std::string_view bytes);
/// Equal length and equal bytes (CRYPTO_memcmp), in time that depends on the length only.
bool constant_time_equal(std::string_view a, std::string_view b);

}  // namespace wikaf::app

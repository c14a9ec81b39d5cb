#include "server/app/crypto.hpp"

#include <openssl/crypto.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/rand.h>

#include <cctype>
#include <limits>
#include <stdexcept>

namespace wikaf::app {

std::array<std::uint8_t, 32> sha256(std::string_view text) {
  std::array<std::uint8_t, 32> out{};
  unsigned int size = 0;
  if (EVP_Digest(text.data(), text.size(), out.data(), &size, EVP_sha256(), nullptr) != 1 || size != out.size())
    throw std::runtime_error("EVP_Digest(SHA-256) failed");
  return out;
}

std::string to_hex(std::string_view bytes) {
  if (bytes.empty()) return "";
  // OPENSSL_buf2hexstr_ex writes upper-case digits (no separator with sep '\0'); the keys' hex is
  // lower-case, as stored since 0001.
  std::string s(bytes.size() * 2 + 1, '\0');
  std::size_t written = 0;
  if (OPENSSL_buf2hexstr_ex(s.data(), s.size(), &written, reinterpret_cast<const unsigned char*>(bytes.data()),
                            bytes.size(), '\0') != 1)
    throw std::runtime_error("OPENSSL_buf2hexstr_ex failed");
  s.resize(bytes.size() * 2);
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string sha256_hex(std::string_view text) {
  const auto d = sha256(text);
  return to_hex(std::string_view(reinterpret_cast<const char*>(d.data()), d.size()));
}

std::string random_bytes(std::size_t n) {
  std::string out(n, '\0');
  if (n > static_cast<std::size_t>(std::numeric_limits<int>::max())) throw std::runtime_error("random_bytes: too many");
  if (n > 0 && RAND_bytes(reinterpret_cast<unsigned char*>(out.data()), static_cast<int>(n)) != 1)
    throw std::runtime_error("RAND_bytes failed: error " + std::to_string(ERR_get_error()));
  return out;
}

bool constant_time_equal(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  return CRYPTO_memcmp(a.data(), b.data(), a.size()) == 0;
}

}  // namespace wikaf::app

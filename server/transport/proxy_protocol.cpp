#include "server/transport/proxy_protocol.hpp"

#include <arpa/inet.h>

#include <algorithm>
#include <cstring>

namespace wikaf::app {
namespace {

constexpr char kSignature[12] = {'\r', '\n', '\r', '\n', '\0', '\r', '\n', 'Q', 'U', 'I', 'T', '\n'};

unsigned byte_at(std::string_view b, std::size_t i) { return static_cast<unsigned char>(b[i]); }

}  // namespace

std::size_t proxy_v2_length(std::string_view first_bytes) {
  if (first_bytes.size() < kProxyV2FixedBytes) return 0;
  if (std::memcmp(first_bytes.data(), kSignature, sizeof kSignature) != 0) return 0;
  const unsigned version = byte_at(first_bytes, 12) >> 4, command = byte_at(first_bytes, 12) & 0x0f;
  if (version != 2 || command > 1) return 0;
  const std::size_t block = (byte_at(first_bytes, 14) << 8) | byte_at(first_bytes, 15);
  if (block > kProxyV2MaxBlockBytes) return 0;
  return kProxyV2FixedBytes + block;
}

ProxyParse parse_proxy_v2(std::string_view bytes, ProxyHeader& out, std::size_t& consumed) {
  const std::size_t known = std::min(bytes.size(), sizeof kSignature);
  if (std::memcmp(bytes.data(), kSignature, known) != 0) return ProxyParse::bad;
  if (bytes.size() < kProxyV2FixedBytes) return ProxyParse::incomplete;
  const std::size_t total = proxy_v2_length(bytes);
  if (total == 0) return ProxyParse::bad;
  if (bytes.size() < total) return ProxyParse::incomplete;
  const std::string_view block = bytes.substr(kProxyV2FixedBytes, total - kProxyV2FixedBytes);
  out = ProxyHeader{};
  if ((byte_at(bytes, 12) & 0x0f) == 0) {  // LOCAL: the block, if any, is ignored
    out.local = true;
    consumed = total;
    return ProxyParse::ok;
  }
  const unsigned family = byte_at(bytes, 13) >> 4, protocol = byte_at(bytes, 13) & 0x0f;
  if (protocol != 1) return ProxyParse::bad;  // TCP (STREAM) only
  char text[INET6_ADDRSTRLEN] = {};
  if (family == 1) {  // IPv4: source, destination (4 bytes each), source port, destination port
    if (block.size() < 12) return ProxyParse::bad;
    ::inet_ntop(AF_INET, block.data(), text, sizeof text);
    out.source_port = static_cast<int>((byte_at(block, 8) << 8) | byte_at(block, 9));
  } else if (family == 2) {  // IPv6: 16 bytes each, then the ports
    if (block.size() < 36) return ProxyParse::bad;
    ::inet_ntop(AF_INET6, block.data(), text, sizeof text);
    out.source_port = static_cast<int>((byte_at(block, 32) << 8) | byte_at(block, 33));
  } else {
    return ProxyParse::bad;
  }
  out.source_addr = text;
  consumed = total;
  return ProxyParse::ok;
}

}  // namespace wikaf::app

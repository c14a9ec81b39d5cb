#pragma once
// The PROXY protocol, version 2 (binary), as HAProxy sends it at the start of a connection: a
// pure parser, so that the transport can take the client's address from a trusted proxy.
#include <cstddef>
#include <string>
#include <string_view>

namespace wikaf::app {

/// The fixed part of a v2 header: 12 signature bytes, version/command, family/protocol, length.
inline constexpr std::size_t kProxyV2FixedBytes = 16;
/// The largest address block accepted (TLVs included); HAProxy's are far below.
inline constexpr std::size_t kProxyV2MaxBlockBytes = 1024;

struct ProxyHeader {
  bool local = false;       ///< LOCAL command (the proxy's own health check): keep the socket's address
  std::string source_addr;  ///< PROXY over TCP/IPv4 or IPv6: the client's address, as text
  int source_port = 0;
};

enum class ProxyParse { incomplete, ok, bad };

/// The length of the whole header (fixed part plus address block) from its first 16 bytes, or 0 if
/// they are not a v2 header (signature, version 2, command, block length at most the maximum).
std::size_t proxy_v2_length(std::string_view first_bytes);

/// Parses a header at the start of bytes: ok with the header and consumed set, incomplete if more
/// bytes are needed, bad otherwise (signature, version, command, a family other than TCP over
/// IPv4/IPv6 for PROXY, an address block shorter than its family's addresses).
ProxyParse parse_proxy_v2(std::string_view bytes, ProxyHeader& out, std::size_t& consumed);

}  // namespace wikaf::app

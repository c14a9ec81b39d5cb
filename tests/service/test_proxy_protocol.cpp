// The PROXY v2 parser: good headers (TCP over IPv4 and IPv6, LOCAL), and every way one can be short
// or wrong.
#include <gtest/gtest.h>

#include <string>

#include "server/transport/proxy_protocol.hpp"

namespace wikaf::app {
namespace {

const std::string kSig("\r\n\r\n\0\r\nQUIT\n", 12);

std::string header(unsigned char ver_cmd, unsigned char fam, const std::string& block) {
  std::string h = kSig;
  h.push_back(static_cast<char>(ver_cmd));
  h.push_back(static_cast<char>(fam));
  h.push_back(static_cast<char>(block.size() >> 8));
  h.push_back(static_cast<char>(block.size() & 0xff));
  return h + block;
}

std::string v4_block() {  // 192.0.2.7:51000 -> 10.0.0.1:443
  return std::string("\xc0\x00\x02\x07\x0a\x00\x00\x01\xc7\x38\x01\xbb", 12);
}

TEST(ProxyProtocol, TcpOverIpv4) {
  const std::string h = header(0x21, 0x11, v4_block()) + "GET / HTTP/1.1\r\n";
  ProxyHeader out;
  std::size_t consumed = 0;
  ASSERT_EQ(parse_proxy_v2(h, out, consumed), ProxyParse::ok);
  EXPECT_FALSE(out.local);
  EXPECT_EQ(out.source_addr, "192.0.2.7");
  EXPECT_EQ(out.source_port, 51000);
  EXPECT_EQ(consumed, 28u);  // the request after it is not taken
  EXPECT_EQ(proxy_v2_length(h), 28u);
}

TEST(ProxyProtocol, TcpOverIpv6WithTlvs) {
  std::string block(36, '\0');
  block[0] = '\x20';
  block[1] = '\x01';
  block[2] = '\x0d';
  block[3] = '\xb8';
  block[15] = '\x05';  // 2001:db8::5
  block[32] = '\x00';
  block[33] = '\x50';                        // port 80
  block += std::string("\x04\x00\x01x", 4);  // a TLV (NOOP), skipped
  const std::string h = header(0x21, 0x21, block);
  ProxyHeader out;
  std::size_t consumed = 0;
  ASSERT_EQ(parse_proxy_v2(h, out, consumed), ProxyParse::ok);
  EXPECT_EQ(out.source_addr, "2001:db8::5");
  EXPECT_EQ(out.source_port, 80);
  EXPECT_EQ(consumed, h.size());
}

TEST(ProxyProtocol, LocalKeepsTheSocketsAddress) {
  ProxyHeader out;
  std::size_t consumed = 0;
  ASSERT_EQ(parse_proxy_v2(header(0x20, 0x00, ""), out, consumed), ProxyParse::ok);
  EXPECT_TRUE(out.local);
  EXPECT_EQ(out.source_addr, "");
  EXPECT_EQ(consumed, 16u);
}

TEST(ProxyProtocol, ShortInputIsIncomplete) {
  const std::string h = header(0x21, 0x11, v4_block());
  ProxyHeader out;
  std::size_t consumed = 0;
  for (std::size_t n :
       {std::size_t{0}, std::size_t{5}, std::size_t{12}, std::size_t{15}, std::size_t{16}, std::size_t{27}})
    EXPECT_EQ(parse_proxy_v2(std::string_view(h).substr(0, n), out, consumed), ProxyParse::incomplete) << n;
  EXPECT_EQ(proxy_v2_length(std::string_view(h).substr(0, 15)), 0u);
}

TEST(ProxyProtocol, BadHeadersAreRefused) {
  ProxyHeader out;
  std::size_t consumed = 0;
  std::string bad_sig = header(0x21, 0x11, v4_block());
  bad_sig[7] = 'X';
  EXPECT_EQ(parse_proxy_v2(bad_sig, out, consumed), ProxyParse::bad);
  EXPECT_EQ(parse_proxy_v2(std::string_view(bad_sig).substr(0, 8), out, consumed), ProxyParse::bad);
  EXPECT_EQ(parse_proxy_v2("PROXY TCP4 1.2.3.4 5.6.7.8 1 2\r\n", out, consumed), ProxyParse::bad);       // v1 text
  EXPECT_EQ(parse_proxy_v2(header(0x11, 0x11, v4_block()), out, consumed), ProxyParse::bad);             // version 1
  EXPECT_EQ(parse_proxy_v2(header(0x22, 0x11, v4_block()), out, consumed), ProxyParse::bad);             // command 2
  EXPECT_EQ(parse_proxy_v2(header(0x21, 0x12, v4_block()), out, consumed), ProxyParse::bad);             // UDP
  EXPECT_EQ(parse_proxy_v2(header(0x21, 0x31, std::string(216, 'u')), out, consumed), ProxyParse::bad);  // unix
  EXPECT_EQ(parse_proxy_v2(header(0x21, 0x11, v4_block().substr(0, 11)), out, consumed), ProxyParse::bad);
  EXPECT_EQ(parse_proxy_v2(header(0x21, 0x21, std::string(35, '\0')), out, consumed), ProxyParse::bad);
  std::string huge = header(0x21, 0x11, v4_block());
  huge[14] = '\x7f';  // an address block of 32 KB announced
  EXPECT_EQ(proxy_v2_length(huge), 0u);
  EXPECT_EQ(parse_proxy_v2(huge, out, consumed), ProxyParse::bad);
}

}  // namespace
}  // namespace wikaf::app

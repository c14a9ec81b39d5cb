#pragma once
// The front-door tests' client end: a TCP connection from a chosen loopback source address
// (127.0.0.2, 127.0.0.3, ... for attackers, 127.0.0.1 for the well-behaved client), optionally
// wrapped in TLS (OpenSSL, verifying the test's own self-signed certificate), with the reads of
// raw_socket.hpp: HTTP responses, WebSocket frames, the end of the stream.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <openssl/err.h>
#include <openssl/ssl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <string>

#include "raw_socket.hpp"

namespace wikaf::app {

/// A connection to 127.0.0.1:port from source (bound before connect), closed at the end of the scope.
class Peer {
 public:
  Peer(const std::string& source, int port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    if (fd_ < 0) return;
    timeval connect_timeout{2, 0};  // Linux: a connect into a full backlog gives up after this
    ::setsockopt(fd_, SOL_SOCKET, SO_SNDTIMEO, &connect_timeout, sizeof connect_timeout);
    sockaddr_in from{};
    from.sin_family = AF_INET;
    ::inet_pton(AF_INET, source.c_str(), &from.sin_addr);
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_port = htons(static_cast<std::uint16_t>(port));
    to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&from), sizeof from) != 0 ||
        ::connect(fd_, reinterpret_cast<sockaddr*>(&to), sizeof to) != 0) {
      ::close(fd_);
      fd_ = -1;
    }
  }
  ~Peer() {
    if (ssl_) SSL_free(ssl_);
    if (ctx_) SSL_CTX_free(ctx_);
    if (fd_ >= 0) ::close(fd_);
  }
  Peer(const Peer&) = delete;
  Peer& operator=(const Peer&) = delete;
  bool ok() const { return fd_ >= 0; }
  int fd() const { return fd_; }
  SSL* ssl() const { return ssl_; }  ///< after start_tls
  void close_now() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

  /// The TLS client handshake, trusting only ca_file, within timeout_s; "" or the reason it failed.
  std::string start_tls(const std::string& ca_file, double timeout_s) {
    ctx_ = SSL_CTX_new(TLS_client_method());
    if (!ctx_ || SSL_CTX_load_verify_locations(ctx_, ca_file.c_str(), nullptr) != 1) return "cannot load " + ca_file;
    SSL_CTX_set_verify(ctx_, SSL_VERIFY_PEER, nullptr);
    ssl_ = SSL_new(ctx_);
    SSL_set_fd(ssl_, fd_);
    set_receive_timeout(timeout_s);
    const int rc = SSL_connect(ssl_);
    set_receive_timeout(0);
    if (rc == 1) return "";
    char text[256];
    ERR_error_string_n(ERR_get_error(), text, sizeof text);
    return std::string("TLS handshake failed: ") + text;
  }

  bool send_all(const std::string& bytes) {
    std::size_t off = 0;
    while (off < bytes.size()) {
      const ssize_t n = ssl_ ? SSL_write(ssl_, bytes.data() + off, static_cast<int>(bytes.size() - off))
                             : ::send(fd_, bytes.data() + off, bytes.size() - off, MSG_NOSIGNAL);
      if (n <= 0) return false;
      off += static_cast<std::size_t>(n);
    }
    return true;
  }

  /// Reads what arrives within timeout_s into buffer(); stops early at the end of the stream
  /// (closed() is then true, a reset included) or when done(buffer()) says so.
  template <class Done>
  std::string& receive(double timeout_s, Done done) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (!closed_ && !done(buffer_)) {
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) break;
      if (!(ssl_ && SSL_pending(ssl_) > 0)) {
        pollfd p{fd_, POLLIN, 0};
        if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
      }
      char buf[65536];
      const ssize_t n = ssl_ ? SSL_read(ssl_, buf, sizeof buf) : ::recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) {
        if (ssl_ && SSL_get_error(ssl_, static_cast<int>(n)) == SSL_ERROR_WANT_READ) continue;
        closed_ = true;
        break;
      }
      buffer_.append(buf, static_cast<std::size_t>(n));
    }
    return buffer_;
  }
  /// True if the peer ends the stream (or resets it) within timeout_s; what it sent stays in buffer().
  bool closed_within(double timeout_s) {
    receive(timeout_s, [](const std::string&) { return false; });
    return closed_;
  }
  /// One HTTP response (head and Content-Length body) within timeout_s, removed from buffer();
  /// status 0 if none came.
  RawHttpResponse http_response(double timeout_s) {
    receive(timeout_s, [](const std::string& b) { return whole_response_length(b) > 0; });
    const std::size_t n = whole_response_length(buffer_);
    if (n == 0) return {};
    RawHttpResponse r = parse_http_response(buffer_.substr(0, n));
    head_ = buffer_.substr(0, buffer_.find("\r\n\r\n"));
    buffer_.erase(0, n);
    return r;
  }
  /// The head of the last response http_response() returned.
  const std::string& last_head() const { return head_; }
  bool closed() const { return closed_; }
  std::string& buffer() { return buffer_; }

 private:
  static std::size_t whole_response_length(const std::string& b) {
    const auto head_end = b.find("\r\n\r\n");
    if (head_end == std::string::npos) return 0;
    std::string lower_head = b.substr(0, head_end);
    for (char& c : lower_head) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    const auto cl = lower_head.find("content-length:");
    const std::size_t length = cl == std::string::npos ? 0 : std::strtoull(lower_head.c_str() + cl + 15, nullptr, 10);
    return b.size() >= head_end + 4 + length ? head_end + 4 + length : 0;
  }
  void set_receive_timeout(double timeout_s) {
    timeval t{static_cast<time_t>(timeout_s),
              static_cast<suseconds_t>((timeout_s - static_cast<long>(timeout_s)) * 1e6)};
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &t, sizeof t);
  }

  int fd_ = -1;
  SSL_CTX* ctx_ = nullptr;
  SSL* ssl_ = nullptr;
  bool closed_ = false;
  std::string buffer_, head_;
};

/// A request with a bearer key (none if empty) and a JSON body (none if empty).
inline std::string http_request(const std::string& method, const std::string& path, const std::string& key = "",
                                const std::string& body = "") {
  std::string r = method + " " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\n";
  if (!key.empty()) r += "Authorization: Bearer " + key + "\r\n";
  if (!body.empty() || method == "POST")
    r += "Content-Type: application/json\r\nContent-Length: " + std::to_string(body.size()) + "\r\n";
  return r + "\r\n" + body;
}

/// The WebSocket opening handshake on path (with an optional bearer key); the response's status
/// (101 on success, 0 if none came within timeout_s).
inline int ws_upgrade(Peer& p, const std::string& path, const std::string& bearer = "", double timeout_s = 2.0) {
  std::string req = "GET " + path +
                    " HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                    "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n";
  if (!bearer.empty()) req += "Authorization: Bearer " + bearer + "\r\n";
  if (!p.send_all(req + "\r\n")) return 0;
  p.receive(timeout_s, [](const std::string& b) { return b.find("\r\n\r\n") != std::string::npos; });
  const auto end = p.buffer().find("\r\n\r\n");
  if (end == std::string::npos || p.buffer().rfind("HTTP/1.1 ", 0) != 0) return 0;
  const int status = std::atoi(p.buffer().c_str() + 9);
  if (status == 101) p.buffer().erase(0, end + 4);
  return status;
}

/// The next server frame (pings skipped) within timeout_s: its opcode, or 0 if none came (closed()
/// tells whether the stream ended).
inline int ws_next(Peer& p, std::string& payload, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  for (;;) {
    int opcode = 0;
    while (take_ws_frame(p.buffer(), opcode, payload))
      if (opcode != 0x9) return opcode;
    const double left = std::chrono::duration<double>(deadline - std::chrono::steady_clock::now()).count();
    if (left <= 0 || p.closed()) return 0;
    p.receive(left, [](const std::string& b) {
      std::string copy = b;
      int op = 0;
      std::string ignored;
      return take_ws_frame(copy, op, ignored);
    });
  }
}

}  // namespace wikaf::app

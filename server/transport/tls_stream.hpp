// A server-side TLS stream for Beast: OpenSSL on the connection's socket with no record buffers of
// its own. Private to the transport (included by http_server.cpp only).
//
// Why not asio::ssl::stream: it keeps four record buffers per connection whatever the connection
// does (two of its own, 2 x 17 KB, and the BIO pair's, 2 x 17 KB), 78 KB per idle TLS connection
// in scripts/tls_memory.py. Here OpenSSL reads from and writes to the socket through a BIO of
// ours:
// - reads: an operation waits for one byte through the beast::tcp_stream (so its deadline holds),
//   then OpenSSL reads the rest straight from the socket (non-blocking) into its own record buffer,
//   which SSL_MODE_RELEASE_BUFFERS frees again when it is empty;
// - writes: the records of one operation are gathered and sent with one non-blocking send; what
//   the socket does not take is written through the tcp_stream (under its deadline).
// An idle connection then holds OpenSSL's own state (about 14 KB with TLS 1.3) and nothing else.
// What OpenSSL writes while reading (a KeyUpdate's answer, alerts, the close_notify answering the
// peer's) is sent by the read itself, and its backlog is bounded. One step reads at most 64 KB from
// the socket, so a peer that streams records without application data (KeyUpdates) cannot keep an
// I/O thread inside one SSL_read: the read then waits through the reactor like any other. A peer
// may send 64 handshake messages after the handshake (KeyUpdates; each costs a key derivation);
// the next fails the connection.
//
// The rules are asio::ssl::stream's: at most one read and one write (or handshake, or shutdown) in
// flight at a time, all on the connection's strand.
#pragma once

#include <openssl/ssl.h>

#include <boost/asio/compose.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core/role.hpp>
#include <boost/beast/core/tcp_stream.hpp>

#include <cstddef>
#include <memory>
#include <string>

namespace wikaf::app::tls {

namespace beast = boost::beast;
namespace net = boost::asio;
using error_code = boost::system::error_code;

/// The connection's state: the socket under its tcp_stream, the SSL object and the ciphertext
/// not yet sent. Its address stays fixed (the BIO points at it) while the stream moves.
class TlsCore {
 public:
  TlsCore(net::ip::tcp::socket socket, SSL_CTX* ctx);
  ~TlsCore();
  TlsCore(const TlsCore&) = delete;
  TlsCore& operator=(const TlsCore&) = delete;

  enum class Next { done, want_read };
  struct Step {
    Next next = Next::done;
    error_code ec;
    std::size_t bytes = 0;
  };
  Step handshake();
  Step read(net::mutable_buffer into);
  /// Encrypts as much of the buffers as one call takes (at least the first non-empty buffer's
  /// start); `bytes` says how much.
  template <typename ConstBufferSequence>
  Step write(const ConstBufferSequence& buffers);
  Step shutdown();

  /// Sends what is pending without blocking; true if something stays for an asynchronous write.
  bool send_now(error_code& ec);
  /// After a read's step: what OpenSSL wrote while reading (a KeyUpdate's answer, an alert, a
  /// close_notify) goes out without blocking, unless a write's asynchronous flush is under way
  /// (it takes it along). An error if it cannot go and more than kMaxUnsentBytes wait: a peer that
  /// provokes answers and reads none is cut.
  error_code send_after_read();
  /// The pending ciphertext, to be written asynchronously; flushed() when that write is done (a
  /// failed one leaves a gap in the records: nothing is sent after it).
  const std::string& start_flush();
  void flushed(const error_code& ec);
  /// The one byte a read waited for, or why the wait ended.
  void waited(const error_code& ec);
  error_code wait_error(const error_code& ec) const;

  beast::tcp_stream tcp;
  char waited_byte = 0;

 private:
  friend struct BioAccess;
  Step write_plain(const void* data, std::size_t size);
  Step result(int ret, std::size_t bytes);
  Step no_wait(Step s);

  SSL* ssl_ = nullptr;
  std::string out_;                        ///< ciphertext produced and not yet sent
  std::string sending_;                    ///< ciphertext in an asynchronous write
  std::size_t read_budget_ = 0;            ///< bytes the BIO may still take from the socket in this step
  int peer_messages_after_handshake_ = 0;  ///< KeyUpdates, refused renegotiations
  bool handshake_done_ = false;
  bool have_byte_ = false, eof_ = false, failed_ = false, flushing_ = false, said_goodbye_ = false;
  int socket_errno_ = 0;
};

template <typename ConstBufferSequence>
TlsCore::Step TlsCore::write(const ConstBufferSequence& buffers) {
  // Small buffers (a WebSocket frame's header and payload, an HTTP head and body) go out as one
  // record, not a record and a send each.
  constexpr std::size_t kGatherBytes = 16384;
  std::size_t count = 0;
  net::const_buffer first;
  for (auto it = net::buffer_sequence_begin(buffers); it != net::buffer_sequence_end(buffers); ++it) {
    const net::const_buffer b(*it);
    if (b.size() == 0) continue;
    if (count++ == 0) first = b;
  }
  if (count <= 1 || first.size() >= kGatherBytes) return write_plain(first.data(), first.size());
  char gathered[kGatherBytes];
  std::size_t n = 0;
  for (auto it = net::buffer_sequence_begin(buffers); it != net::buffer_sequence_end(buffers) && n < kGatherBytes; ++it)
    n += net::buffer_copy(net::buffer(gathered + n, kGatherBytes - n), net::const_buffer(*it));
  return write_plain(gathered, n);
}

namespace detail {

/// Completes a composed operation with or without a byte count.
template <bool kBytes, typename Self>
void complete(Self& self, const error_code& ec, std::size_t bytes) {
  if constexpr (kBytes)
    self.complete(ec, bytes);
  else
    self.complete(ec);
}

/// Handshake, write and shutdown: one OpenSSL step; then the pending ciphertext out (a
/// non-blocking send, the rest through the tcp_stream); then, if the step needs the peer's
/// records, a wait for them and the step again.
template <bool kBytes, typename StepFn>
class WriterOp {
 public:
  WriterOp(TlsCore& core, StepFn step) : core_(core), step_(std::move(step)) {}

  template <typename Self>
  void operator()(Self& self, error_code ec = {}, std::size_t = 0) {
    switch (state_) {
      case State::start: result_ = step_(core_); break;
      case State::flushing:
        core_.flushed(ec);
        if (ec) return done(self, ec);
        break;
      case State::waiting:
        core_.waited(ec);
        if (ec) return done(self, core_.wait_error(ec));
        result_ = step_(core_);
        break;
      case State::posted: return complete<kBytes>(self, result_.ec, result_.bytes);
    }
    error_code send_ec;
    if (core_.send_now(send_ec)) {
      state_ = State::flushing;
      waited_ = true;
      return net::async_write(core_.tcp, net::buffer(core_.start_flush()), std::move(self));
    }
    if (send_ec) return done(self, send_ec);
    if (result_.ec) return done(self, result_.ec);
    if (result_.next == TlsCore::Next::want_read) {
      state_ = State::waiting;
      waited_ = true;
      return core_.tcp.async_read_some(net::buffer(&core_.waited_byte, 1), std::move(self));
    }
    done(self, {});
  }

 private:
  enum class State { start, flushing, waiting, posted };
  template <typename Self>
  void done(Self& self, const error_code& ec) {
    result_.ec = ec;
    if (ec) result_.bytes = 0;
    if (!waited_) {
      // Completed without waiting: the handler must not run inside the initiating call.
      state_ = State::posted;
      return net::post(core_.tcp.get_executor(), std::move(self));
    }
    complete<kBytes>(self, result_.ec, result_.bytes);
  }

  TlsCore& core_;
  StepFn step_;
  TlsCore::Step result_;
  State state_ = State::start;
  bool waited_ = false;
};

/// A read: OpenSSL's records from the socket; while there are none, a wait for one byte.
class ReadOp {
 public:
  ReadOp(TlsCore& core, net::mutable_buffer into) : core_(core), into_(into) {}

  template <typename Self>
  void operator()(Self& self, error_code ec = {}, std::size_t = 0) {
    switch (state_) {
      case State::start: break;
      case State::waiting:
        core_.waited(ec);
        if (ec) return self.complete(core_.wait_error(ec), 0);
        break;
      case State::posted: return self.complete(result_.ec, result_.bytes);
    }
    result_ = core_.read(into_);
    if (const error_code sent = core_.send_after_read(); sent && !result_.ec) result_ = {TlsCore::Next::done, sent, 0};
    if (result_.next == TlsCore::Next::want_read && !result_.ec) {
      state_ = State::waiting;
      return core_.tcp.async_read_some(net::buffer(&core_.waited_byte, 1), std::move(self));
    }
    if (state_ == State::start) {
      state_ = State::posted;
      return net::post(core_.tcp.get_executor(), std::move(self));
    }
    self.complete(result_.ec, result_.bytes);
  }

 private:
  enum class State { start, waiting, posted };
  TlsCore& core_;
  net::mutable_buffer into_;
  TlsCore::Step result_;
  State state_ = State::start;
};

}  // namespace detail

/// The stream: a moveable handle on its TlsCore; next_layer() is the beast::tcp_stream, whose
/// deadlines (expires_after, expires_at) bound every wait and asynchronous write.
class TlsStream {
 public:
  using next_layer_type = beast::tcp_stream;
  using executor_type = beast::tcp_stream::executor_type;

  TlsStream(net::ip::tcp::socket socket, SSL_CTX* ctx) : core_(std::make_unique<TlsCore>(std::move(socket), ctx)) {}

  executor_type get_executor() noexcept { return core_->tcp.get_executor(); }
  next_layer_type& next_layer() noexcept { return core_->tcp; }
  const next_layer_type& next_layer() const noexcept { return core_->tcp; }

  template <typename Handler>
  auto async_handshake(Handler&& handler) {
    return net::async_compose<Handler, void(error_code)>(writer<false>([](TlsCore& c) { return c.handshake(); }),
                                                         handler, core_->tcp);
  }

  template <typename Handler>
  auto async_shutdown(Handler&& handler) {
    return net::async_compose<Handler, void(error_code)>(writer<false>([](TlsCore& c) { return c.shutdown(); }),
                                                         handler, core_->tcp);
  }

  template <typename MutableBufferSequence, typename Handler>
  auto async_read_some(const MutableBufferSequence& buffers, Handler&& handler) {
    net::mutable_buffer first;
    for (auto it = net::buffer_sequence_begin(buffers); it != net::buffer_sequence_end(buffers); ++it)
      if (net::mutable_buffer b(*it); b.size() > 0) {
        first = b;
        break;
      }
    return net::async_compose<Handler, void(error_code, std::size_t)>(detail::ReadOp(*core_, first), handler,
                                                                      core_->tcp);
  }

  template <typename ConstBufferSequence, typename Handler>
  auto async_write_some(const ConstBufferSequence& buffers, Handler&& handler) {
    return net::async_compose<Handler, void(error_code, std::size_t)>(
        writer<true>([buffers](TlsCore& c) { return c.write(buffers); }), handler, core_->tcp);
  }

 private:
  template <bool kBytes, typename StepFn>
  detail::WriterOp<kBytes, StepFn> writer(StepFn step) {
    return detail::WriterOp<kBytes, StepFn>(*core_, std::move(step));
  }

  std::unique_ptr<TlsCore> core_;
};

/// WebSocket teardown (found by argument-dependent lookup): close_notify. The connection closes the
/// socket when its close completes (http_server.cpp), as with asio's SSL stream.
template <typename TeardownHandler>
void async_teardown(beast::role_type, TlsStream& stream, TeardownHandler&& handler) {
  stream.async_shutdown(std::forward<TeardownHandler>(handler));
}
void teardown(beast::role_type, TlsStream& stream, error_code& ec);

}  // namespace wikaf::app::tls

// OpenSSL on the connection's socket through a BIO of ours: see tls_stream.hpp.
#include "server/transport/tls_stream.hpp"

#include <openssl/bio.h>
#include <openssl/err.h>
#include <sys/socket.h>

#include <boost/asio/ssl/error.hpp>

#include <algorithm>
#include <cerrno>

namespace wikaf::app::tls {

/// The BIO's callbacks: reads come from the byte a read waited for, then straight from the socket;
/// writes go to the core's pending ciphertext, sent when the OpenSSL call has returned.
struct BioAccess {
  static TlsCore& core(BIO* bio) { return *static_cast<TlsCore*>(BIO_get_data(bio)); }

  static int write(BIO* bio, const char* data, int size) {
    BIO_clear_retry_flags(bio);
    if (size <= 0) return 0;
    try {  // no exception through OpenSSL's C frames
      core(bio).out_.append(data, static_cast<std::size_t>(size));
    } catch (const std::bad_alloc&) {
      return -1;
    }
    return size;
  }

  static int read(BIO* bio, char* into, int size) {
    BIO_clear_retry_flags(bio);
    if (size <= 0) return 0;
    TlsCore& c = core(bio);
    int n = 0;
    if (c.have_byte_) {
      into[0] = c.waited_byte;
      c.have_byte_ = false;
      n = 1;
      if (size == 1) return 1;
    }
    if (c.read_budget_ == 0) {  // this step has read enough: the rest after a wait in the reactor
      if (n > 0) return n;
      BIO_set_retry_read(bio);
      return -1;
    }
    const std::size_t want = std::min(static_cast<std::size_t>(size - n), c.read_budget_);
    const ssize_t got = ::recv(c.tcp.socket().native_handle(), into + n, want, MSG_DONTWAIT);
    if (got > 0) {
      c.read_budget_ -= static_cast<std::size_t>(got);
      return n + static_cast<int>(got);
    }
    if (got == 0) {
      c.eof_ = true;
      return n;
    }
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
      if (n > 0) return n;
      BIO_set_retry_read(bio);
      return -1;
    }
    c.socket_errno_ = errno;
    return n > 0 ? n : -1;
  }

  static long ctrl(BIO*, int cmd, long, void*) { return cmd == BIO_CTRL_FLUSH ? 1 : 0; }

  /// OpenSSL's message callback: counts the peer's handshake messages after the handshake; past the
  /// bound the step reads nothing more and the read fails.
  static void message(int write_p, int, int content_type, const void*, std::size_t, SSL*, void* arg) {
    TlsCore& c = *static_cast<TlsCore*>(arg);
    if (write_p || content_type != SSL3_RT_HANDSHAKE || !c.handshake_done_) return;
    if (++c.peer_messages_after_handshake_ > kMaxPeerMessagesAfterHandshake) c.read_budget_ = 0;
  }
  static constexpr int kMaxPeerMessagesAfterHandshake = 64;

  static int create(BIO* bio) {
    BIO_set_init(bio, 1);
    return 1;
  }
};

namespace {

BIO_METHOD* bio_method() {
  static BIO_METHOD* const method = [] {
    BIO_METHOD* m = BIO_meth_new(BIO_get_new_index() | BIO_TYPE_SOURCE_SINK, "wikaf socket");
    if (m) {
      BIO_meth_set_write(m, &BioAccess::write);
      BIO_meth_set_read(m, &BioAccess::read);
      BIO_meth_set_ctrl(m, &BioAccess::ctrl);
      BIO_meth_set_create(m, &BioAccess::create);
    }
    return m;
  }();
  return method;
}

constexpr std::size_t kMaxWriteBytes = 16384;    ///< plaintext encrypted by one write step (a record)
constexpr std::size_t kReadBudgetBytes = 65536;  ///< ciphertext one step takes from the socket
constexpr std::size_t kMaxUnsentBytes = 65536;   ///< what reads produced and the peer did not take

}  // namespace

TlsCore::TlsCore(net::ip::tcp::socket socket, SSL_CTX* ctx) : tcp(std::move(socket)) {
  BIO_METHOD* method = bio_method();
  if (!method) return;
  ssl_ = SSL_new(ctx);
  if (!ssl_) return;
  BIO* bio = BIO_new(method);
  if (!bio) {
    SSL_free(ssl_);
    ssl_ = nullptr;
    return;
  }
  BIO_set_data(bio, this);
  SSL_set_bio(ssl_, bio, bio);  // one BIO for both directions; the SSL object owns it
  SSL_set_accept_state(ssl_);
  SSL_set_msg_callback(ssl_, &BioAccess::message);
  SSL_set_msg_callback_arg(ssl_, this);
  // OpenSSL then reads all that has arrived (up to its record buffer) in one call, not a record's
  // header and body in two.
  SSL_set_read_ahead(ssl_, 1);
}

TlsCore::~TlsCore() {
  if (ssl_) SSL_free(ssl_);
}

TlsCore::Step TlsCore::result(int ret, std::size_t bytes) {
  Step s;
  if (peer_messages_after_handshake_ > BioAccess::kMaxPeerMessagesAfterHandshake) {
    failed_ = true;
    ERR_clear_error();
    return Step{Next::done, net::error::connection_aborted, 0};
  }
  if (ret == 1) {
    s.bytes = bytes;
    return s;
  }
  const int e = SSL_get_error(ssl_, ret);
  if (e == SSL_ERROR_WANT_READ && !eof_ && socket_errno_ == 0) {
    s.next = Next::want_read;
  } else if (e == SSL_ERROR_ZERO_RETURN) {
    s.ec = net::error::eof;  // the peer's close_notify: ours answers it (sent after the read)
    if (!said_goodbye_) {
      said_goodbye_ = true;
      SSL_shutdown(ssl_);
    }
  } else {
    failed_ = true;
    if (socket_errno_ != 0)
      s.ec = error_code(socket_errno_, boost::system::system_category());
    else if (eof_)
      s.ec = net::ssl::error::stream_truncated;  // the peer closed without close_notify
    else if (const unsigned long err = ERR_get_error(); err != 0)
      s.ec = error_code(static_cast<int>(err), net::error::get_ssl_category());
    else
      s.ec = net::error::connection_aborted;
  }
  ERR_clear_error();
  return s;
}

TlsCore::Step TlsCore::no_wait(Step s) {
  // Only a read (and the handshake) waits for the peer's records: a write or a shutdown that
  // wanted them (a renegotiation, which is off) would be a second wait beside a read's.
  if (s.next == Next::want_read && !s.ec) {
    failed_ = true;
    return Step{Next::done, net::error::operation_not_supported, 0};
  }
  return s;
}

TlsCore::Step TlsCore::handshake() {
  if (!ssl_) return Step{Next::done, net::error::no_memory, 0};
  read_budget_ = kReadBudgetBytes;
  ERR_clear_error();
  Step s = result(SSL_do_handshake(ssl_), 0);
  if (!s.ec && s.next == Next::done) handshake_done_ = true;
  return s;
}

TlsCore::Step TlsCore::read(net::mutable_buffer into) {
  if (!ssl_) return Step{Next::done, net::error::no_memory, 0};
  if (into.size() == 0) return Step{};
  if (peer_messages_after_handshake_ > BioAccess::kMaxPeerMessagesAfterHandshake)
    return Step{Next::done, net::error::connection_aborted, 0};
  read_budget_ = kReadBudgetBytes;
  ERR_clear_error();
  std::size_t n = 0;
  const int ret = SSL_read_ex(ssl_, into.data(), into.size(), &n);
  Step s = result(ret, n);
  // A KeyUpdate that asked for ours leaves OpenSSL one to send with its next write: send it now
  // (send_after_read does), not with the next answer, which may be long in coming.
  if (!s.ec && SSL_get_key_update_type(ssl_) != SSL_KEY_UPDATE_NONE) {
    ERR_clear_error();
    if (SSL_key_update(ssl_, SSL_KEY_UPDATE_NOT_REQUESTED) != 1 || SSL_do_handshake(ssl_) != 1) {
      failed_ = true;
      ERR_clear_error();
      return Step{Next::done, net::error::connection_aborted, 0};
    }
  }
  return s;
}

TlsCore::Step TlsCore::write_plain(const void* data, std::size_t size) {
  if (!ssl_) return Step{Next::done, net::error::no_memory, 0};
  if (size == 0) return Step{};
  ERR_clear_error();
  std::size_t n = 0;
  const int ret = SSL_write_ex(ssl_, data, std::min(size, kMaxWriteBytes), &n);
  return no_wait(result(ret, n));
}

TlsCore::Step TlsCore::shutdown() {
  // Not after a fatal error (OpenSSL's rule) and not before the handshake: nothing to say then.
  if (!ssl_ || failed_ || said_goodbye_ || !SSL_is_init_finished(ssl_)) return Step{};
  said_goodbye_ = true;
  ERR_clear_error();
  const int ret = SSL_shutdown(ssl_);  // 0: our close_notify is out, the peer's not read; enough
  if (ret >= 0) {
    ERR_clear_error();
    return Step{};
  }
  return no_wait(result(ret, 0));
}

bool TlsCore::send_now(error_code& ec) {
  if (out_.empty() || flushing_) return false;
  const ssize_t n = ::send(tcp.socket().native_handle(), out_.data(), out_.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
  if (n == static_cast<ssize_t>(out_.size())) {
    std::string().swap(out_);
    return false;
  }
  if (n > 0) {
    out_.erase(0, static_cast<std::size_t>(n));
  } else if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
    ec = error_code(errno, boost::system::system_category());
    std::string().swap(out_);
    return false;
  }
  return true;
}

error_code TlsCore::send_after_read() {
  error_code ec;
  send_now(ec);
  if (!ec && out_.size() > kMaxUnsentBytes) ec = net::error::no_buffer_space;
  return ec;
}

const std::string& TlsCore::start_flush() {
  flushing_ = true;
  sending_ = std::move(out_);
  out_ = std::string();
  return sending_;
}

void TlsCore::flushed(const error_code& ec) {
  flushing_ = false;
  if (ec) failed_ = true;
  std::string().swap(sending_);
}

void TlsCore::waited(const error_code& ec) {
  if (!ec) have_byte_ = true;
}

error_code TlsCore::wait_error(const error_code& ec) const {
  return ec == net::error::eof ? error_code(net::ssl::error::stream_truncated) : ec;
}

void teardown(beast::role_type, TlsStream& stream, error_code& ec) {
  // Only WebSocket's synchronous close calls it; the server closes asynchronously.
  ec = net::error::operation_not_supported;
  beast::close_socket(stream.next_layer());
}

}  // namespace wikaf::app::tls

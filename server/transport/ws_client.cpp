// Boost.Beast behind WsClient (with http_server.cpp the only Beast users).
#include "server/transport/ws_client.hpp"

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>
#include <boost/beast/websocket/ssl.hpp>

#include <chrono>
#include <optional>
#include <variant>

namespace wikaf::app {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
namespace ssl = net::ssl;
using tcp = net::ip::tcp;

using PlainWs = websocket::stream<tcp::socket>;
using TlsWs = websocket::stream<beast::ssl_stream<tcp::socket>>;

}  // namespace

struct WsClient::Impl {
  net::io_context ioc;
  std::optional<ssl::context> tls;
  std::optional<PlainWs> plain;
  std::optional<TlsWs> secure;
  bool open = false;
  int status = 0;
  websocket::response_type response;  ///< the upgrade's answer

  template <class F>
  auto with(F&& f) {
    return secure ? f(*secure) : f(*plain);
  }
};

WsClient::WsClient() : impl_(std::make_unique<Impl>()) {}
WsClient::~WsClient() { close(); }

bool WsClient::connect(const std::string& host, int port, const std::string& path, const std::string& bearer,
                       std::string& error, const std::string& ca_file) {
  try {
    tcp::resolver resolver(impl_->ioc);
    auto results = resolver.resolve(host, std::to_string(port));
    if (ca_file.empty()) {
      impl_->plain.emplace(impl_->ioc);
    } else {
      impl_->tls.emplace(ssl::context::tls_client);
      impl_->tls->load_verify_file(ca_file);
      impl_->tls->set_verify_mode(ssl::verify_peer);
      impl_->secure.emplace(impl_->ioc, *impl_->tls);
    }
    websocket::response_type& response = impl_->response;
    response = {};
    impl_->with([&](auto& ws) {
      auto& socket = beast::get_lowest_layer(ws);
      net::connect(socket, results.begin(), results.end());
      socket.set_option(tcp::no_delay(true));
      if constexpr (std::is_same_v<std::decay_t<decltype(ws)>, TlsWs>)
        ws.next_layer().handshake(ssl::stream_base::client);
      if (!bearer.empty())
        ws.set_option(websocket::stream_base::decorator(
            [bearer](websocket::request_type& req) { req.set(http::field::authorization, "Bearer " + bearer); }));
      // The asynchronous handshake: Boost 1.74's blocking one leaves the response empty when the
      // upgrade is declined (and status() would not say why).
      beast::error_code ec = net::error::would_block;
      ws.async_handshake(response, host + ":" + std::to_string(port), path, [&ec](beast::error_code e) { ec = e; });
      impl_->ioc.restart();
      impl_->ioc.run();
      impl_->status = static_cast<int>(response.result_int());
      if (ec) throw beast::system_error(ec);
      return 0;
    });
    impl_->open = true;
    return true;
  } catch (const std::exception& e) {
    error = e.what();
    return false;
  }
}

bool WsClient::send(const std::string& text, std::string& error) {
  beast::error_code ec;
  impl_->with([&](auto& ws) {
    ws.text(true);
    ws.write(net::buffer(text), ec);
    return 0;
  });
  if (ec) error = ec.message();
  return !ec;
}

bool WsClient::receive(std::string& text, double timeout_s, std::string& error) {
  if (!impl_->plain && !impl_->secure) return error = "not connected", false;
  // A blocking read with a deadline: run the async read on the client's own io_context.
  beast::flat_buffer buffer;
  beast::error_code result = net::error::would_block;
  impl_->with([&](auto& ws) {
    ws.async_read(buffer, [&](beast::error_code ec, std::size_t) { result = ec; });
    return 0;
  });
  impl_->ioc.restart();
  impl_->ioc.run_for(
      std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(timeout_s)));
  if (result == net::error::would_block) {
    impl_->with([](auto& ws) {
      beast::error_code ignored;
      beast::get_lowest_layer(ws).cancel(ignored);
      return 0;
    });
    impl_->ioc.restart();
    impl_->ioc.run();
    error = "timeout";
    impl_->open = false;
    return false;
  }
  if (result) {
    error = result == websocket::error::closed
                ? "closed: " + std::to_string(close_code()) + " " + impl_->with([](auto& ws) {
                    return std::string(ws.reason().reason.data(), ws.reason().reason.size());
                  })
                : result.message();
    impl_->open = false;
    return false;
  }
  text = beast::buffers_to_string(buffer.data());
  return true;
}

int WsClient::status() const { return impl_->status; }

std::string WsClient::header(const std::string& name) const {
  const auto it = impl_->response.find(name);
  return it == impl_->response.end() ? "" : std::string(it->value());
}

int WsClient::close_code() const {
  if (!impl_->plain && !impl_->secure) return 0;
  return static_cast<int>(impl_->with([](auto& ws) { return ws.reason().code; }));
}

void WsClient::close() {
  if (!impl_ || !impl_->open) return;
  impl_->open = false;
  beast::error_code ec;
  impl_->with([&](auto& ws) {
    ws.close(websocket::close_code::normal, ec);
    return 0;
  });
}

}  // namespace wikaf::app

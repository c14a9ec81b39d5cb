#pragma once
// Bytes for the engine's own binary records (session_state, prefilter_record): integers
// little-endian, doubles as their IEEE-754 bits, so that a record reads back bit for bit on any
// machine. Reader keeps its first failure (past the end, a value out of range) and reads defaults
// after it. Pure: no I/O.
#include <cstdint>
#include <cstring>
#include <optional>
#include <string>
#include <string_view>

#include "engine/state.hpp"

namespace wikaf::engine::bytes {

class Writer {
 public:
  void u64(std::uint64_t v) {
    for (int i = 0; i < 8; ++i) out_.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  }
  void u32(std::uint32_t v) {
    for (int i = 0; i < 4; ++i) out_.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  }
  void i64(std::int64_t v) { u64(static_cast<std::uint64_t>(v)); }
  void f64(double v) {
    std::uint64_t bits = 0;
    std::memcpy(&bits, &v, sizeof bits);
    u64(bits);
  }
  void u8(std::uint8_t v) { out_.push_back(static_cast<char>(v)); }
  void flag(bool v) { out_.push_back(v ? '\1' : '\0'); }
  void opt(const std::optional<double>& v) {
    flag(v.has_value());
    f64(v.value_or(0.0));
  }
  void opt_int(const std::optional<std::int64_t>& v) {
    flag(v.has_value());
    i64(v.value_or(0));
  }
  void text(const std::string& s) {
    u64(s.size());
    out_ += s;
  }
  void vec(const StateVector& x) {
    i64(x.size());
    for (Eigen::Index i = 0; i < x.size(); ++i) f64(x(i));
  }
  void mat(const StateMatrix& m) {
    i64(m.rows());
    i64(m.cols());
    for (Eigen::Index r = 0; r < m.rows(); ++r)
      for (Eigen::Index c = 0; c < m.cols(); ++c) f64(m(r, c));
  }
  std::string& bytes() { return out_; }

 private:
  std::string out_;
};

/// Reads what Writer wrote; the first failure (past the end, a value out of its range) is kept in
/// error() and every later read returns a default.
class Reader {
 public:
  explicit Reader(std::string_view in) : in_(in) {}
  bool ok() const { return error_.empty(); }
  const std::string& error() const { return error_; }
  bool at_end() const { return pos_ == in_.size(); }
  std::size_t remaining() const { return in_.size() - pos_; }
  void fail(const std::string& what) {
    if (error_.empty()) error_ = what + " (at byte " + std::to_string(pos_) + ")";
  }
  /// After the last read: bytes left over are the failure `trailing`. True if nothing failed, else
  /// false with `error` set to `prefix` and the first failure.
  bool finish(const char* trailing, const std::string& prefix, std::string& error) {
    if (ok() && !at_end()) fail(trailing);
    if (!ok()) error = prefix + error_;
    return ok();
  }

  std::uint64_t u64() {
    if (!take(8)) return 0;
    std::uint64_t v = 0;
    for (int i = 0; i < 8; ++i) v |= std::uint64_t{static_cast<unsigned char>(in_[pos_ - 8 + i])} << (8 * i);
    return v;
  }
  std::uint32_t u32() {
    if (!take(4)) return 0;
    std::uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= std::uint32_t{static_cast<unsigned char>(in_[pos_ - 4 + i])} << (8 * i);
    return v;
  }
  std::uint8_t u8() { return take(1) ? static_cast<std::uint8_t>(in_[pos_ - 1]) : 0; }
  std::int64_t i64() { return static_cast<std::int64_t>(u64()); }
  /// Passes over `n` bytes (read by the caller from the input it gave).
  void skip(std::size_t n) { take(n); }
  /// An integer within [low, high], else a failure naming `what`.
  std::int64_t ranged(std::int64_t low, std::int64_t high, const char* what) {
    const std::int64_t v = i64();
    if (ok() && (v < low || v > high)) fail(std::string(what) + " out of range");
    return ok() ? v : low;
  }
  int small(std::int64_t low, std::int64_t high, const char* what) { return static_cast<int>(ranged(low, high, what)); }
  double f64() {
    const std::uint64_t bits = u64();
    double v = 0.0;
    std::memcpy(&v, &bits, sizeof v);
    return v;
  }
  bool flag() {
    if (!take(1)) return false;
    const char c = in_[pos_ - 1];
    if (c != '\0' && c != '\1') fail("a flag that is neither 0 nor 1");
    return c == '\1';
  }
  std::optional<double> opt() {
    const bool has = flag();
    const double v = f64();
    return has && ok() ? std::optional<double>(v) : std::nullopt;
  }
  std::optional<std::int64_t> opt_int(std::int64_t low, std::int64_t high, const char* what) {
    const bool has = flag();
    const std::int64_t v = has ? ranged(low, high, what) : i64();
    return has && ok() ? std::optional<std::int64_t>(v) : std::nullopt;
  }
  /// A vector of exactly `size` elements.
  StateVector vec(Eigen::Index size, const char* what) {
    const std::int64_t n = i64();
    if (ok() && n != size)
      fail(std::string(what) + ": " + std::to_string(n) + " elements, expected " + std::to_string(size));
    StateVector x(ok() ? size : 0);
    for (Eigen::Index i = 0; i < x.size(); ++i) x(i) = f64();
    return x;
  }
  /// A square matrix of exactly `size` rows.
  StateMatrix mat(Eigen::Index size, const char* what) {
    const std::int64_t rows = i64(), cols = i64();
    if (ok() && (rows != size || cols != size))
      fail(std::string(what) + ": " + std::to_string(rows) + "x" + std::to_string(cols) + ", expected " +
           std::to_string(size) + "x" + std::to_string(size));
    StateMatrix m(ok() ? size : 0, ok() ? size : 0);
    for (Eigen::Index r = 0; r < m.rows(); ++r)
      for (Eigen::Index c = 0; c < m.cols(); ++c) m(r, c) = f64();
    return m;
  }

 private:
  bool take(std::size_t n) {
    if (!ok()) return false;
    if (remaining() < n) {
      fail("truncated");
      return false;
    }
    pos_ += n;
    return true;
  }
  std::string_view in_;
  std::size_t pos_ = 0;
  std::string error_;
};

}  // namespace wikaf::engine::bytes

#include "server/codec/json_codec.hpp"

#include <charconv>
#include <climits>
#include <cmath>
#include <cstdint>
#include <string_view>
#include <nlohmann/json.hpp>
#include <sstream>

#include "engine/units.hpp"
#include "server/codec/validation.hpp"

namespace wikaf::app {

using nlohmann::json;
using nlohmann::ordered_json;
namespace eng = wikaf::engine;
using validation::Checker;
using validation::element;
using validation::member;
using validation::unknown_key;
using validation::Where;

namespace {

constexpr long long kMaxSteps = 1000000000000LL;

/// The member key of an epoch as an array of readings (one per sensor slot at most); null when
/// absent or null, or (with the error in c) when it is not such an array.
template <class J>
const J* reading_array(const J& j, const char* key, Checker& c, const Where& at) {
  const J* m = member(j, key);
  if (!m || m->is_null()) return nullptr;
  if (!m->is_array()) {
    c.fail(at, key, "must be an array");
    return nullptr;
  }
  if (m->size() > static_cast<size_t>(eng::kSensorSlots)) {
    c.fail(at, key, "at most " + std::to_string(eng::kSensorSlots) + " readings (one per sensor slot)", true);
    return nullptr;
  }
  return m;
}

/// A reading's sensor slot (member key, default 0), each slot once per epoch; -1 on an error.
template <class J>
int reading_slot(const J& o, const char* key, const Where& w, bool used[eng::kSensorSlots], Checker& c) {
  long long s = 0;
  if (!c.integer(o, key, w, s, false, 0, eng::kSensorSlots - 1) && c.error) return -1;
  if (used[s]) {
    c.fail(w, key, "two readings for the same sensor slot", true);
    return -1;
  }
  used[s] = true;
  return static_cast<int>(s);
}

bool not_an_object(const Where& w, Checker& c) {
  std::string field = w.str();
  field.pop_back();  // "gnss[0]", not "gnss[0]."
  return c.fail(std::move(field), "must be an object");
}

/// Each element of the reading array key through decode_one(object, where, slots used); false on
/// the first error.
template <class J, class F>
bool decode_readings(const J& j, const char* key, Checker& c, const Where& at, F&& decode_one) {
  const J* a = reading_array(j, key, c, at);
  if (!a) return !c.error;
  bool used[eng::kSensorSlots] = {};
  for (size_t i = 0; i < a->size(); ++i) {
    const J& o = element(*a, i);
    const Where p = at.in(key, static_cast<long>(i));
    if (!o.is_object()) return not_an_object(p, c);
    if (!decode_one(o, p, used)) return false;
  }
  return !c.error;
}

template <class J>
bool decode_gnss_fix(const J& o, const Where& p, bool used[eng::kSensorSlots], Checker& c, eng::Epoch& e) {
  static const char* const known[] = {"receiver",   "lat_deg", "lon_deg",   "height_m",  "accuracy_m",
                                      "satellites", "hdop",    "speed_mps", "course_deg"};
  if (!c.only(o, p, known)) return false;
  eng::GnssFix f;
  if ((f.receiver = reading_slot(o, "receiver", p, used, c)) < 0) return false;
  if (!c.number(o, "lat_deg", p, f.lat_deg, true, -90, 90)) return false;
  if (!c.number(o, "lon_deg", p, f.lon_deg, true, -180, 180)) return false;
  f.height_m = c.opt_number(o, "height_m", p, -1000, 100000);
  f.accuracy_m = c.opt_number(o, "accuracy_m", p, 0, 1e6);
  double d;
  long long n;
  if (c.integer(o, "satellites", p, n, false, 0, 1000)) f.satellites = static_cast<int>(n);
  f.hdop = c.opt_number(o, "hdop", p, 0, 1000);
  f.speed_mps = c.opt_number(o, "speed_mps", p, 0, 1000);
  if (c.number(o, "course_deg", p, d, false, -360, 360)) f.course_rad = eng::deg_to_rad(d);
  if (c.error) return false;
  e.gnss.push_back(f);
  return true;
}

template <class J>
bool decode_compass_reading(const J& o, const Where& p, bool used[eng::kSensorSlots], Checker& c, eng::Epoch& e) {
  static const char* const known[] = {"sensor", "azimuth_deg", "azimuth_gon", "field_ut"};
  if (!c.only(o, p, known)) return false;
  eng::CompassReading r;
  if ((r.sensor = reading_slot(o, "sensor", p, used, c)) < 0) return false;
  double v;
  const bool has_deg = member(o, "azimuth_deg") != nullptr, has_gon = member(o, "azimuth_gon") != nullptr;
  if (has_deg == has_gon) return c.fail(p, "azimuth_deg", "give exactly one of azimuth_deg and azimuth_gon");
  if (has_deg) {
    if (!c.number(o, "azimuth_deg", p, v, true, -360, 360)) return false;
    r.azimuth_rad = eng::wrap_angle_rad(eng::deg_to_rad(v));
  } else {
    if (!c.number(o, "azimuth_gon", p, v, true, -400, 400)) return false;
    r.azimuth_rad = eng::wrap_angle_rad(eng::gon_to_rad(v));
  }
  r.field_ut = c.opt_number(o, "field_ut", p, 0, 10000);
  if (c.error) return false;
  e.compass.push_back(r);
  return true;
}

template <class J>
bool decode_pressure_reading(const J& o, const Where& p, bool used[eng::kSensorSlots], Checker& c, eng::Epoch& e) {
  static const char* const known[] = {"sensor", "pressure_hpa", "temperature_c"};
  if (!c.only(o, p, known)) return false;
  eng::PressureReading r;
  if ((r.sensor = reading_slot(o, "sensor", p, used, c)) < 0) return false;
  if (!c.number(o, "pressure_hpa", p, r.pressure_hpa, true, 100, 1200)) return false;
  r.temperature_c = c.opt_number(o, "temperature_c", p, -90, 70);
  if (c.error) return false;
  e.pressure.push_back(r);
  return true;
}

template <class J>
bool decode_steps(const J& j, Checker& c, const Where& at, eng::Epoch& e) {
  const J* m = member(j, "steps");
  if (!m || m->is_null()) return true;
  const Where p = at.in("steps");
  if (!m->is_object()) return c.fail(at, "steps", "must be an object");
  static const char* const known[] = {"count", "step_length_m"};
  if (!c.only(*m, p, known)) return false;
  eng::StepReading s;
  long long n;
  if (!c.integer(*m, "count", p, n, true, 0, kMaxSteps)) return false;
  s.count = n;
  s.step_length_m = c.opt_number(*m, "step_length_m", p, 0.05, 3.0);
  if (c.error) return false;
  e.steps = s;
  return true;
}

template <class J>
bool decode_anchor(const J& j, Checker& c, const Where& at, eng::Epoch& e) {
  const J* m = member(j, "anchor");
  if (!m || m->is_null()) return true;
  const Where p = at.in("anchor");
  if (!m->is_object()) return c.fail(at, "anchor", "must be an object");
  static const char* const known[] = {"lat_deg", "lon_deg", "floor", "sigma_m"};
  if (!c.only(*m, p, known)) return false;
  eng::Anchor a;
  if (!c.number(*m, "lat_deg", p, a.lat_deg, true, -90, 90)) return false;
  if (!c.number(*m, "lon_deg", p, a.lon_deg, true, -180, 180)) return false;
  long long f;
  if (c.integer(*m, "floor", p, f, false, -200, 300)) a.floor = static_cast<int>(f);
  double s;
  if (c.number(*m, "sigma_m", p, s, false, 0.01, 1e5)) a.sigma_m = s;
  if (c.error) return false;
  e.anchor = a;
  return true;
}

template <class J>
bool decode_epoch_json(const J& j, eng::Epoch& e, Checker& c, const Where& at, SeqRule seq_rule) {
  if (!j.is_object()) return c.fail(at.str(), "an epoch must be a JSON object");
  static const char* const known[] = {"t_s", "seq", "gnss", "compass", "pressure", "steps", "anchor"};
  if (auto k = unknown_key(j, known)) return c.fail(at.str() + *k, "unknown field");
  e = eng::Epoch{};
  if (!c.number(j, "t_s", at, e.t_s, true, -1e12, 1e12)) return false;
  long long seq;
  if (c.integer(j, "seq", at, seq, seq_rule == SeqRule::required, 0, (1LL << 53))) e.seq = seq;
  if (c.error) return false;
  using Used = bool[eng::kSensorSlots];
  return decode_readings(j, "gnss", c, at,
                         [&](const J& o, const Where& p, Used& u) { return decode_gnss_fix(o, p, u, c, e); }) &&
         decode_readings(j, "compass", c, at,
                         [&](const J& o, const Where& p, Used& u) { return decode_compass_reading(o, p, u, c, e); }) &&
         decode_readings(j, "pressure", c, at,
                         [&](const J& o, const Where& p, Used& u) { return decode_pressure_reading(o, p, u, c, e); }) &&
         decode_steps(j, c, at, e) && decode_anchor(j, c, at, e) && !c.error;
}

}  // namespace

std::optional<DecodeError> decode_epoch(const std::string& text, eng::Epoch& out, SeqRule seq) {
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded()) return DecodeError{"", "not valid JSON", false};
  Checker c;
  decode_epoch_json(j, out, c, Where{}, seq);
  return c.error;
}

namespace {

// ---- the fast path -----------------------------------------------------------------------------
//
// Uploading epochs is the service's hot path, and nlohmann's DOM parse of a batch cost more CPU
// than the engine (perf: 16 % of the server for the parse, 12 % for the conversion and the copy of
// each epoch's text). The fast path parses the text once into a flat arena (FlatNode) and decodes
// it with the same decode_epoch_json as the DOM. It only takes what an ordinary upload holds:
// strings without escapes or bytes above 0x7f, numbers of at most 18 digits for integers, objects
// without duplicate keys, at most kMaxFlatDepth levels. For anything else, and for every input
// that does not decode cleanly, the caller runs the DOM path instead, which is the reference: the
// answers, errors included, are the DOM's by construction (tests/service/test_epoch_decoder.cpp and
// the epoch fuzz target compare the two).

constexpr int kMaxFlatDepth = 8;
// Epochs and messages are small: an epoch has 7 members, a reading at most 9, an array inside an
// epoch 2 elements. Past these bounds the fast path declines, so that a hostile text costs the DOM's
// O(n log n) and memory, not the duplicate check's O(n^2) or an arena node per element.
constexpr int kMaxFlatMembers = 32;
constexpr int kMaxFlatNestedElements = 8;

struct FlatNode {
  enum class Kind : std::uint8_t { null, boolean, integer, real, string, array, object };
  Kind kind = Kind::null;
  bool truth = false;       ///< a boolean's value
  long long integer = 0;    ///< an integer's value
  double real = 0.0;        ///< a number with a fraction or exponent
  std::string_view text;    ///< a string's content
  std::string_view key;     ///< the key of an object member
  std::string_view source;  ///< the value's own text in the document
  int first = -1;           ///< first child (array element or object member)
  int next = -1;            ///< next sibling
  int count = 0;            ///< number of children
  const std::vector<FlatNode>* arena = nullptr;

  bool is_null() const { return kind == Kind::null; }
  bool is_object() const { return kind == Kind::object; }
  bool is_array() const { return kind == Kind::array; }
  bool is_string() const { return kind == Kind::string; }
  bool is_boolean() const { return kind == Kind::boolean; }
  bool is_number() const { return kind == Kind::integer || kind == Kind::real; }
  bool is_number_integer() const { return kind == Kind::integer; }
  std::size_t size() const { return static_cast<std::size_t>(count); }
  const FlatNode& child(int i) const { return (*arena)[static_cast<std::size_t>(i)]; }
};

const FlatNode* member(const FlatNode& j, const char* key) {
  if (!j.is_object()) return nullptr;
  for (int c = j.first; c >= 0; c = j.child(c).next)
    if (j.child(c).key == key) return &j.child(c);
  return nullptr;
}
const FlatNode& element(const FlatNode& j, std::size_t i) {
  int c = j.first;
  for (; i > 0; --i) c = j.child(c).next;
  return j.child(c);
}
double number_value(const FlatNode& j) {
  // As nlohmann: an integer token is kept as an integer and converted when a double is asked for.
  return j.kind == FlatNode::Kind::integer ? static_cast<double>(j.integer) : j.real;
}
long long integer_value(const FlatNode& j) { return j.integer; }
template <std::size_t N>
std::optional<std::string> unknown_key(const FlatNode& j, const char* const (&known)[N]) {
  for (int c = j.first; c >= 0; c = j.child(c).next) {
    bool ok = false;
    for (const char* k : known) ok = ok || j.child(c).key == k;
    if (!ok) return std::string(j.child(c).key);
  }
  return std::nullopt;
}

class FlatParser {
 public:
  FlatParser(std::string_view text, std::vector<FlatNode>& arena)
      : p_(text.data()), end_(text.data() + text.size()), arena_(arena) {}

  /// Parses one value; its index in the arena, or -1 if the fast path does not take the text.
  int value(int depth = 0) {
    skip_whitespace();
    if (p_ == end_) return -1;
    const char* start = p_;
    const int idx = static_cast<int>(arena_.size());
    arena_.emplace_back();
    arena_.back().arena = &arena_;
    // Indices only from here on: the recursion grows the arena and moves its elements.
    switch (*p_) {
      case '{':
      case '[': {
        const bool object = *p_ == '{';
        arena_[idx].kind = object ? FlatNode::Kind::object : FlatNode::Kind::array;
        ++p_;
        skip_whitespace();
        if (p_ != end_ && *p_ == (object ? '}' : ']')) {
          ++p_;
          break;
        }
        if (depth + 1 >= kMaxFlatDepth) return -1;
        for (int last = -1;;) {
          if (arena_[idx].count >= (object ? kMaxFlatMembers : depth == 0 ? INT_MAX : kMaxFlatNestedElements))
            return -1;
          std::string_view key;
          if (object) {
            skip_whitespace();
            if (!string(key)) return -1;
            skip_whitespace();
            if (p_ == end_ || *p_ != ':') return -1;
            ++p_;
          }
          if (!object && depth == 0) {  // a batch: its elements are epochs, objects
            skip_whitespace();
            if (p_ == end_ || *p_ != '{') return -1;
          }
          const int child = value(depth + 1);
          if (child < 0) return -1;
          if (object) {
            for (int c = arena_[idx].first; c >= 0; c = arena_[c].next)
              if (arena_[c].key == key) return -1;  // a duplicate key: nlohmann keeps the last one
            arena_[child].key = key;
          }
          if (last < 0)
            arena_[idx].first = child;
          else
            arena_[last].next = child;
          last = child;
          ++arena_[idx].count;
          skip_whitespace();
          if (p_ == end_) return -1;
          if (*p_ == ',') {
            ++p_;
            continue;
          }
          if (*p_ != (object ? '}' : ']')) return -1;
          ++p_;
          break;
        }
        break;
      }
      case '"': {
        std::string_view text;
        if (!string(text)) return -1;
        arena_[idx].kind = FlatNode::Kind::string;
        arena_[idx].text = text;
        break;
      }
      case 't':
        if (!literal("true")) return -1;
        arena_[idx].kind = FlatNode::Kind::boolean;
        arena_[idx].truth = true;
        break;
      case 'f':
        if (!literal("false")) return -1;
        arena_[idx].kind = FlatNode::Kind::boolean;
        break;
      case 'n':
        if (!literal("null")) return -1;
        break;
      default:
        if (!number(arena_[idx])) return -1;
        break;
    }
    arena_[idx].source = std::string_view(start, static_cast<std::size_t>(p_ - start));
    return idx;
  }

  /// True if only whitespace is left.
  bool at_end() {
    skip_whitespace();
    return p_ == end_;
  }

 private:
  void skip_whitespace() {
    while (p_ != end_ && (*p_ == ' ' || *p_ == '\t' || *p_ == '\n' || *p_ == '\r')) ++p_;
  }
  bool literal(std::string_view word) {
    if (static_cast<std::size_t>(end_ - p_) < word.size() || std::string_view(p_, word.size()) != word) return false;
    p_ += word.size();
    return true;
  }
  bool string(std::string_view& out) {
    if (p_ == end_ || *p_ != '"') return false;
    const char* start = ++p_;
    for (; p_ != end_; ++p_) {
      const auto c = static_cast<unsigned char>(*p_);
      if (c == '"') {
        out = std::string_view(start, static_cast<std::size_t>(p_ - start));
        ++p_;
        return true;
      }
      if (c == '\\' || c < 0x20 || c >= 0x80) return false;  // escapes, control bytes, UTF-8: the DOM's
    }
    return false;
  }
  static bool digit(char c) { return c >= '0' && c <= '9'; }
  /// JSON's number grammar; integers as long long, the rest as the nearest double (from_chars
  /// rounds correctly, as the strtod nlohmann calls does).
  bool number(FlatNode& n) {
    const char* start = p_;
    if (p_ != end_ && *p_ == '-') ++p_;
    if (p_ == end_) return false;
    if (*p_ == '0') {
      ++p_;
    } else if (*p_ >= '1' && *p_ <= '9') {
      while (p_ != end_ && digit(*p_)) ++p_;
    } else {
      return false;
    }
    bool integral = true;
    if (p_ != end_ && *p_ == '.') {
      integral = false;
      ++p_;
      if (p_ == end_ || !digit(*p_)) return false;
      while (p_ != end_ && digit(*p_)) ++p_;
    }
    if (p_ != end_ && (*p_ == 'e' || *p_ == 'E')) {
      integral = false;
      ++p_;
      if (p_ != end_ && (*p_ == '+' || *p_ == '-')) ++p_;
      if (p_ == end_ || !digit(*p_)) return false;
      while (p_ != end_ && digit(*p_)) ++p_;
    }
    if (integral) {
      if (p_ - start > (*start == '-' ? 19 : 18)) return false;  // beyond 18 digits: the DOM's
      const auto r = std::from_chars(start, p_, n.integer);
      if (r.ec != std::errc{} || r.ptr != p_) return false;
      n.kind = FlatNode::Kind::integer;
      return true;
    }
    const auto r = std::from_chars(start, p_, n.real);
    if (r.ec != std::errc{} || r.ptr != p_) return false;  // out of range: the DOM's
    n.kind = FlatNode::Kind::real;
    return true;
  }

  const char* p_;
  const char* end_;
  std::vector<FlatNode>& arena_;
};

/// The text with the whitespace outside strings removed (the fast path's strings have no escapes).
std::string compact_json(std::string_view s) {
  std::string out(s.size(), '\0');
  char* w = out.data();  // written through a pointer: push_back's capacity check per byte cost more
  bool in_string = false;
  for (const char c : s) {
    if (in_string) {
      *w++ = c;
      in_string = c != '"';
    } else if (c != ' ' && c != '\t' && c != '\n' && c != '\r') {
      *w++ = c;
      in_string = c == '"';
    }
  }
  out.resize(static_cast<std::size_t>(w - out.data()));
  return out;
}

/// The fast path of decode_epochs: true if it decoded the whole text (out and texts appended),
/// false if the DOM path must answer (out and texts then as they were).
bool fast_decode_epochs(const std::string& text, std::vector<eng::Epoch>& out, std::vector<std::string>* texts,
                        SeqRule seq) {
  const std::size_t out_size = out.size(), texts_size = texts ? texts->size() : 0;
  auto give_up = [&] {
    out.resize(out_size);
    if (texts) texts->resize(texts_size);
    return false;
  };
  const std::size_t first = text.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return false;
  std::vector<FlatNode> arena;
  Checker c;
  if (text[first] == '[') {
    arena.reserve(32 + text.size() / 16);
    FlatParser parser(text, arena);
    const int root = parser.value();
    if (root < 0 || !parser.at_end() || arena[root].count == 0) return give_up();
    out.reserve(out.size() + arena[root].size());
    long i = 0;
    for (int e = arena[root].first; e >= 0; e = arena[e].next, ++i) {
      eng::Epoch epoch;
      Where at;
      at.batch_index = i;
      if (!decode_epoch_json(arena[e], epoch, c, at, seq)) return give_up();
      out.push_back(std::move(epoch));
      if (texts) texts->push_back(compact_json(arena[e].source));
    }
    return true;
  }
  // JSON lines, as the DOM path reads them: getline's lines, blank ones skipped.
  std::string_view rest(text);
  long lineno = 0;
  while (!rest.empty()) {
    const std::size_t nl = rest.find('\n');
    std::string_view line = rest.substr(0, nl);
    rest = nl == std::string_view::npos ? std::string_view() : rest.substr(nl + 1);
    ++lineno;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    arena.clear();
    FlatParser parser(line, arena);
    const int root = parser.value();
    if (root < 0 || !parser.at_end()) return give_up();
    const FlatNode* obj = &arena[root];
    if (obj->is_object() && member(*obj, "epoch") && member(*obj, "truth")) obj = member(*obj, "epoch");
    eng::Epoch epoch;
    Where at;
    at.line = lineno;
    if (!decode_epoch_json(*obj, epoch, c, at, seq)) return give_up();
    out.push_back(std::move(epoch));
    if (texts) {
      if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
      texts->emplace_back(line);
    }
  }
  return true;
}

/// The fast path of decode_client_message: true if it answered (out filled), false if the DOM
/// path must.
bool fast_decode_client_message(const std::string& text, ClientMessage& out) {
  std::vector<FlatNode> arena;
  arena.reserve(32 + text.size() / 16);
  FlatParser parser(text, arena);
  const int root_index = parser.value();
  if (root_index < 0 || !parser.at_end() || !arena[root_index].is_object()) return false;
  const FlatNode& root = arena[root_index];
  const auto string_member = [&](const char* name) -> std::string {
    const FlatNode* m = member(root, name);
    return m && m->is_string() ? std::string(m->text) : std::string();
  };
  out.type = string_member("type");
  out.key = string_member("key");
  out.session_id = string_member("session_id");
  if (const FlatNode* m = member(root, "explain")) out.explain = m->is_boolean() && m->truth;
  const FlatNode* epoch = nullptr;
  if (out.type == "epoch") {
    epoch = member(root, "epoch");
    if (!epoch) return true;
  } else if (out.type.empty()) {
    epoch = &root;
  } else {
    return true;
  }
  out.has_epoch = true;
  if (epoch->is_array() && epoch->size() != 1) {
    out.epoch_error = DecodeError{"", "one epoch per message", false};
    return true;
  }
  const FlatNode& one = epoch->is_array() ? element(*epoch, 0) : *epoch;
  Checker c;
  eng::Epoch e;
  if (!decode_epoch_json(one, e, c, Where{}, SeqRule::required)) return false;  // the DOM path words the error
  out.epochs.push_back(std::move(e));
  out.epoch_texts.push_back(compact_json(one.source));  // one line, as stored and replayed
  return true;
}

// ---- the DOM path (the reference) --------------------------------------------------------------

/// The elements of a JSON array's text (already parsed, so valid), each as its own text with the
/// whitespace outside strings removed: numbers and strings stay as the client wrote them.
bool split_array_elements(const std::string& s, std::size_t open_bracket, std::vector<std::string>& out) {
  std::string cur;
  int depth = 0;
  bool in_string = false;
  for (std::size_t i = open_bracket + 1; i < s.size(); ++i) {
    const char c = s[i];
    if (in_string) {
      cur.push_back(c);
      if (c == '\\' && i + 1 < s.size())
        cur.push_back(s[++i]);
      else if (c == '"')
        in_string = false;
      continue;
    }
    switch (c) {
      case ' ':
      case '\t':
      case '\r':
      case '\n': continue;
      case '"': {  // a key: copied up to its closing quote at once
        const std::size_t end = s.find_first_of("\"\\", i + 1);
        if (end == std::string::npos) return false;
        cur.append(s, i, end - i);
        i = end - 1;
        in_string = true;
        continue;
      }
      case '{':
      case '[': ++depth; break;
      case '}':
      case ']':
        if (depth == 0) {
          if (!cur.empty()) out.push_back(std::move(cur));
          return true;
        }
        --depth;
        break;
      case ',':
        if (depth == 0) {
          out.push_back(std::move(cur));
          cur.clear();
          continue;
        }
        break;
      default: break;
    }
    cur.push_back(c);
  }
  return false;
}

std::optional<DecodeError> dom_decode_epochs_into(const std::string& text, std::vector<eng::Epoch>& out,
                                                  std::vector<std::string>* texts, SeqRule seq) {
  size_t first = text.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return DecodeError{"", "no epochs", false};
  Checker c;
  if (text[first] == '[') {
    const json j = json::parse(text, nullptr, false);
    if (j.is_discarded()) return DecodeError{"", "not valid JSON", false};
    if (j.empty()) return DecodeError{"", "no epochs (an empty batch)", false};
    for (size_t i = 0; i < j.size(); ++i) {
      eng::Epoch e;
      Where at;
      at.batch_index = static_cast<long>(i);
      if (!decode_epoch_json(j[i], e, c, at, seq)) return c.error;
      out.push_back(std::move(e));
    }
    const std::size_t texts_before = texts ? texts->size() : 0;
    if (texts && (!split_array_elements(text, first, *texts) || texts->size() - texts_before != j.size()))
      return DecodeError{"", "the batch could not be split into epochs", false};
    return std::nullopt;
  }
  // JSON lines (a single object is one line).
  std::istringstream in(text);
  std::string line;
  long lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const json j = json::parse(line, nullptr, false);
    if (j.is_discarded()) return DecodeError{"line " + std::to_string(lineno), "not valid JSON", false};
    eng::Epoch e;
    const json& obj = j.is_object() && j.contains("epoch") && j.contains("truth") ? j["epoch"] : j;
    Where at;
    at.line = lineno;
    if (!decode_epoch_json(obj, e, c, at, seq)) return c.error;
    out.push_back(std::move(e));
    if (texts) {
      if (!line.empty() && line.back() == '\r') line.pop_back();
      texts->push_back(line);
    }
  }
  return std::nullopt;
}

}  // namespace

namespace reference {

std::optional<DecodeError> decode_epochs(const std::string& text, std::vector<eng::Epoch>& out,
                                         std::vector<std::string>* texts, SeqRule seq) {
  // On an error nothing is left behind in out or texts that a caller might store.
  const std::size_t out_size = out.size(), texts_size = texts ? texts->size() : 0;
  std::optional<DecodeError> error = dom_decode_epochs_into(text, out, texts, seq);
  if (error) {
    out.resize(out_size);
    if (texts) texts->resize(texts_size);
  }
  return error;
}

bool decode_client_message(const std::string& text, ClientMessage& out) {
  out = ClientMessage{};
  const json j = json::parse(text, nullptr, false);
  if (!j.is_object()) return false;
  const auto string_member = [&](const char* name) -> std::string {
    auto it = j.find(name);
    return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
  };
  out.type = string_member("type");
  out.key = string_member("key");
  out.session_id = string_member("session_id");
  if (auto it = j.find("explain"); it != j.end()) out.explain = it->is_boolean() && it->get<bool>();
  const json* epoch = nullptr;
  if (out.type == "epoch") {
    auto it = j.find("epoch");
    if (it == j.end()) return true;
    epoch = &*it;
  } else if (out.type.empty()) {
    epoch = &j;
  } else {
    return true;
  }
  out.has_epoch = true;
  Checker c;
  // One epoch per message; an array of exactly one is taken as that epoch.
  const json& one = epoch->is_array() && epoch->size() == 1 ? epoch->front() : *epoch;
  if (epoch->is_array() && epoch->size() != 1) {
    out.epoch_error = DecodeError{"", "one epoch per message", false};
    return true;
  }
  eng::Epoch e;
  if (!decode_epoch_json(one, e, c, Where{}, SeqRule::required)) {
    out.epoch_error = c.error;
    return true;
  }
  out.epochs.push_back(std::move(e));
  out.epoch_texts.push_back(one.dump());  // one line of compact JSON, as stored and replayed
  return true;
}

}  // namespace reference

bool fast_path_decodes(const std::string& text) {
  std::vector<eng::Epoch> epochs;
  std::vector<std::string> texts;
  return fast_decode_epochs(text, epochs, &texts, SeqRule::required);
}

std::optional<DecodeError> decode_epochs(const std::string& text, std::vector<eng::Epoch>& out,
                                         std::vector<std::string>* texts, SeqRule seq) {
  if (fast_decode_epochs(text, out, texts, seq)) return std::nullopt;
  return reference::decode_epochs(text, out, texts, seq);
}

bool decode_client_message(const std::string& text, ClientMessage& out) {
  out = ClientMessage{};
  if (fast_decode_client_message(text, out)) return true;
  return reference::decode_client_message(text, out);
}

std::string encode_epoch(const eng::Epoch& e) {
  json j;
  j["t_s"] = e.t_s;
  if (e.seq >= 0) j["seq"] = e.seq;
  if (!e.gnss.empty()) {
    json a = json::array();
    for (const eng::GnssFix& f : e.gnss) {
      json o = {{"receiver", f.receiver}, {"lat_deg", f.lat_deg}, {"lon_deg", f.lon_deg}};
      if (f.height_m) o["height_m"] = *f.height_m;
      if (f.accuracy_m) o["accuracy_m"] = *f.accuracy_m;
      if (f.satellites) o["satellites"] = *f.satellites;
      if (f.hdop) o["hdop"] = *f.hdop;
      if (f.speed_mps) o["speed_mps"] = *f.speed_mps;
      if (f.course_rad) o["course_deg"] = eng::rad_to_deg(*f.course_rad);
      a.push_back(o);
    }
    j["gnss"] = a;
  }
  if (!e.compass.empty()) {
    json a = json::array();
    for (const eng::CompassReading& c : e.compass) {
      json o = {{"sensor", c.sensor}, {"azimuth_deg", eng::rad_to_deg(c.azimuth_rad)}};
      if (c.field_ut) o["field_ut"] = *c.field_ut;
      a.push_back(o);
    }
    j["compass"] = a;
  }
  if (!e.pressure.empty()) {
    json a = json::array();
    for (const eng::PressureReading& p : e.pressure) {
      json o = {{"sensor", p.sensor}, {"pressure_hpa", p.pressure_hpa}};
      if (p.temperature_c) o["temperature_c"] = *p.temperature_c;
      a.push_back(o);
    }
    j["pressure"] = a;
  }
  if (e.steps) {
    j["steps"] = {{"count", e.steps->count}};
    if (e.steps->step_length_m) j["steps"]["step_length_m"] = *e.steps->step_length_m;
  }
  if (e.anchor) {
    j["anchor"] = {{"lat_deg", e.anchor->lat_deg}, {"lon_deg", e.anchor->lon_deg}, {"sigma_m", e.anchor->sigma_m}};
    if (e.anchor->floor) j["anchor"]["floor"] = *e.anchor->floor;
  }
  return j.dump();
}

namespace {

/// A compact JSON text written member by member: the estimate is written on every epoch, and
/// building a document first (a std::map per object) cost more than the filter itself.
class JsonWriter {
 public:
  explicit JsonWriter(std::string& out) : out_(out) {}
  JsonWriter& open_object() { return value_start(), out_.push_back('{'), first_ = true, *this; }
  JsonWriter& close_object() { return out_.push_back('}'), first_ = false, *this; }
  JsonWriter& open_array() { return value_start(), out_.push_back('['), first_ = true, *this; }
  JsonWriter& close_array() { return out_.push_back(']'), first_ = false, *this; }
  JsonWriter& key(std::string_view k) {
    if (!first_) out_.push_back(',');
    string_body(k);
    out_.push_back(':');
    after_key_ = true;
    return *this;
  }
  JsonWriter& value(std::string_view v) { return value_start(), string_body(v), *this; }
  JsonWriter& value(const char* v) { return value(std::string_view(v)); }
  JsonWriter& value(bool v) { return value_start(), out_ += v ? "true" : "false", *this; }
  JsonWriter& value(std::int64_t v) { return value_start(), out_ += std::to_string(v), *this; }
  JsonWriter& value(int v) { return value(static_cast<std::int64_t>(v)); }
  /// Shortest text that reads back to the same double; NaN and infinities as null (as JSON has none).
  JsonWriter& value(double v) {
    value_start();
    if (!std::isfinite(v)) return out_ += "null", *this;
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    out_.append(buf, r.ptr);
    return *this;
  }
  template <class T>
  JsonWriter& member(std::string_view k, const T& v) {
    return key(k).value(v);
  }

 private:
  void value_start() {
    if (!after_key_ && !first_) out_.push_back(',');
    after_key_ = false;
    first_ = false;
  }
  /// A quoted string: quote, backslash and control characters escaped, invalid UTF-8 replaced by U+FFFD.
  void string_body(std::string_view v) {
    out_.push_back('"');
    for (std::size_t i = 0; i < v.size();) {
      std::size_t plain = i;  // a run that needs no escaping is appended at once
      while (plain < v.size() && static_cast<unsigned char>(v[plain]) >= 0x20 &&
             static_cast<unsigned char>(v[plain]) < 0x80 && v[plain] != '"' && v[plain] != '\\')
        ++plain;
      if (plain > i) {
        out_.append(v.data() + i, plain - i);
        i = plain;
        continue;
      }
      const auto c = static_cast<unsigned char>(v[i]);
      if (c == '"' || c == '\\') {
        out_.push_back('\\');
        out_.push_back(static_cast<char>(c));
        ++i;
      } else if (c < 0x20) {
        static constexpr char kHex[] = "0123456789abcdef";
        switch (c) {
          case '\n': out_ += "\\n"; break;
          case '\t': out_ += "\\t"; break;
          case '\r': out_ += "\\r"; break;
          case '\b': out_ += "\\b"; break;
          case '\f': out_ += "\\f"; break;
          default: out_ += "\\u00", out_.push_back(kHex[c >> 4]), out_.push_back(kHex[c & 15]);
        }
        ++i;
      } else {
        const std::size_t n = utf8_sequence_length(v, i);
        if (n == 0) {
          out_ += "\xEF\xBF\xBD";
          ++i;
        } else {
          out_.append(v.data() + i, n);
          i += n;
        }
      }
    }
    out_.push_back('"');
  }
  /// Length of the well-formed UTF-8 sequence at v[i] (RFC 3629), 0 if it is not one.
  static std::size_t utf8_sequence_length(std::string_view v, std::size_t i) {
    const auto b = [&](std::size_t k) { return static_cast<unsigned char>(v[i + k]); };
    const auto cont = [&](std::size_t k) { return i + k < v.size() && (b(k) & 0xC0) == 0x80; };
    const unsigned char c = b(0);
    if (c >= 0xC2 && c <= 0xDF) return cont(1) ? 2 : 0;
    if (c >= 0xE0 && c <= 0xEF) {
      if (!cont(1) || !cont(2)) return 0;
      if ((c == 0xE0 && b(1) < 0xA0) || (c == 0xED && b(1) > 0x9F)) return 0;  // overlong, surrogate
      return 3;
    }
    if (c >= 0xF0 && c <= 0xF4) {
      if (!cont(1) || !cont(2) || !cont(3)) return 0;
      if ((c == 0xF0 && b(1) < 0x90) || (c == 0xF4 && b(1) > 0x8F)) return 0;  // overlong, above U+10FFFF
      return 4;
    }
    return 0;
  }

  std::string& out_;
  bool first_ = true;
  bool after_key_ = false;
};

/// A reading's sigma with its unit in the member's name: a compass in degrees (beside the heading in
/// degrees; the engine holds radians), the steps as a speed in m/s, positions (GNSS per axis, the
/// anchor) in metres.
void sigma_member(JsonWriter& x, const eng::ReadingOutcome& r) {
  if (r.reading.rfind("compass", 0) == 0)
    x.member("sigma_deg", eng::rad_to_deg(r.sigma));
  else if (r.reading == "steps")
    x.member("sigma_mps", r.sigma);
  else
    x.member("sigma_m", r.sigma);
}

}  // namespace

std::string canonical_epoch_text(const eng::Epoch& e) {
  // The decoded values as the engine holds them (angles in radians, exactly), in a fixed member
  // order, each number in its shortest round-trip form: a function of the epoch alone, whatever
  // the client's spelling. Written by hand, as the estimate is: it is computed for every epoch.
  std::string out;
  out.reserve(256);
  JsonWriter w(out);
  const auto opt = [&w](const char* k, const std::optional<double>& v) {
    if (v) w.member(k, *v);
  };
  w.open_object().member("t_s", e.t_s).member("seq", static_cast<std::int64_t>(e.seq));
  w.key("gnss").open_array();
  for (const eng::GnssFix& f : e.gnss) {
    w.open_object().member("receiver", f.receiver).member("lat_deg", f.lat_deg).member("lon_deg", f.lon_deg);
    opt("height_m", f.height_m), opt("accuracy_m", f.accuracy_m);
    if (f.satellites) w.member("satellites", *f.satellites);
    opt("hdop", f.hdop), opt("speed_mps", f.speed_mps), opt("course_rad", f.course_rad);
    w.close_object();
  }
  w.close_array().key("compass").open_array();
  for (const eng::CompassReading& c : e.compass) {
    w.open_object().member("sensor", c.sensor).member("azimuth_rad", c.azimuth_rad);
    opt("field_ut", c.field_ut);
    w.close_object();
  }
  w.close_array().key("pressure").open_array();
  for (const eng::PressureReading& p : e.pressure) {
    w.open_object().member("sensor", p.sensor).member("pressure_hpa", p.pressure_hpa);
    opt("temperature_c", p.temperature_c);
    w.close_object();
  }
  w.close_array();
  if (e.steps) {
    w.key("steps").open_object().member("count", static_cast<std::int64_t>(e.steps->count));
    opt("step_length_m", e.steps->step_length_m);
    w.close_object();
  }
  if (e.anchor) {
    w.key("anchor").open_object().member("lat_deg", e.anchor->lat_deg).member("lon_deg", e.anchor->lon_deg);
    w.member("sigma_m", e.anchor->sigma_m);
    if (e.anchor->floor) w.member("floor", *e.anchor->floor);
    w.close_object();
  }
  w.close_object();
  return out;
}

std::string encode_estimate(const eng::Estimate& e, bool with_explanation) {
  EncodedEstimate both = encode_estimate_both(e, with_explanation);
  return with_explanation ? std::move(both.with_explanation) : std::move(both.plain);
}

EncodedEstimate encode_estimate_both(const eng::Estimate& e, bool with_explanation) {
  EncodedEstimate both;
  std::string& out = both.plain;
  out.reserve(384);
  JsonWriter w(out);
  w.open_object().member("t_s", e.t_s);
  if (e.seq >= 0) w.member("seq", static_cast<std::int64_t>(e.seq));
  w.member("valid", e.valid).member("mode", eng::to_string(e.mode));
  if (e.valid) {
    w.member("lat_deg", e.lat_deg).member("lon_deg", e.lon_deg).member("y_east_m", e.y_east_m);
    w.member("x_north_m", e.x_north_m).member("sigma_m", e.sigma_m);
    w.key("cov_m2").open_object().member("yy", e.cov_yy_m2).member("yx", e.cov_yx_m2).member("xx", e.cov_xx_m2);
    w.close_object();
    w.member("heading_deg", eng::rad_to_deg(e.heading_rad))
        .member("heading_sigma_deg", eng::rad_to_deg(e.heading_sigma_rad));
    w.member("speed_mps", e.speed_mps).member("speed_sigma_mps", e.speed_sigma_mps);
  }
  if (e.height_m) w.member("height_m", *e.height_m);
  if (e.floor) w.member("floor", *e.floor).member("floor_probability", e.floor_probability);
  w.key("situation").open_object().member("gnss_class", eng::to_string(e.situation.gnss_class));
  w.member("magnetic_disturbance", e.situation.magnetic_disturbance).member("standstill", e.situation.standstill);
  w.member("gait", eng::to_string(e.situation.gait)).member("vertical", eng::to_string(e.situation.vertical));
  w.close_object();
  w.key("flags").open_array();
  for (const std::string& f : e.flags) w.value(f);
  w.close_array().close_object();
  if (with_explanation) {  // last, so that strip_explanation leaves exactly the text without it
    std::string& full = both.with_explanation;
    full.reserve(out.size() + 1024);
    full.assign(out, 0, out.size() - 1);  // reopen the object for one more member
    full.push_back(',');
    JsonWriter x(full);
    x.key("explanation").open_object().key("readings").open_array();
    for (const eng::ReadingOutcome& r : e.readings) {
      x.open_object().member("reading", r.reading).member("verdict", eng::to_string(r.verdict));
      sigma_member(x, r);
      x.member("used", r.used);
      if (r.update) x.member("filter", eng::to_string(*r.update)).member("test_statistic", r.test_statistic);
      x.close_object();
    }
    x.close_array().key("reasons").open_array();
    for (const eng::Reason& r : e.reasons)
      x.open_object()
          .member("code", r.code)
          .member("rule", r.rule)
          .member("reading", r.reading)
          .member("text", r.text)
          .close_object();
    x.close_array().close_object().close_object();
  }
  return both;
}

std::optional<DecodeError> decode_estimate(const std::string& text, eng::Estimate& out) {
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return DecodeError{"", "an estimate must be a JSON object", false};
  const auto number = [&](const char* name, double& to) -> bool {
    if (!j.contains(name)) return true;
    if (!j[name].is_number()) return false;
    to = j[name].get<double>();
    return true;
  };
  out = eng::Estimate{};
  if (!j.contains("t_s") || !number("t_s", out.t_s)) return DecodeError{"t_s", "must be a number", false};
  if (j.contains("seq") && j["seq"].is_number_integer()) out.seq = j["seq"].get<std::int64_t>();
  out.valid = j.value("valid", false);
  if (!number("lat_deg", out.lat_deg) || !number("lon_deg", out.lon_deg) || !number("y_east_m", out.y_east_m) ||
      !number("x_north_m", out.x_north_m) || !number("sigma_m", out.sigma_m) || !number("speed_mps", out.speed_mps) ||
      !number("speed_sigma_mps", out.speed_sigma_mps))
    return DecodeError{"", "a number member is not a number", false};
  double heading_deg = 0.0, heading_sigma_deg = 0.0;
  if (!number("heading_deg", heading_deg) || !number("heading_sigma_deg", heading_sigma_deg))
    return DecodeError{"heading_deg", "must be a number", false};
  out.heading_rad = eng::deg_to_rad(heading_deg);
  out.heading_sigma_rad = eng::deg_to_rad(heading_sigma_deg);
  if (j.contains("cov_m2") && j["cov_m2"].is_object()) {
    const json& c = j["cov_m2"];
    out.cov_yy_m2 = c.value("yy", 0.0);
    out.cov_yx_m2 = c.value("yx", 0.0);
    out.cov_xx_m2 = c.value("xx", 0.0);
  }
  if (j.contains("height_m") && j["height_m"].is_number()) out.height_m = j["height_m"].get<double>();
  if (j.contains("floor") && j["floor"].is_number_integer()) out.floor = j["floor"].get<int>();
  out.floor_probability = j.value("floor_probability", 0.0);
  const std::string mode = j.value("mode", "uninitialised");
  for (eng::EstimateMode m : {eng::EstimateMode::uninitialised, eng::EstimateMode::fused,
                              eng::EstimateMode::dead_reckoning, eng::EstimateMode::standstill})
    if (mode == eng::to_string(m)) out.mode = m;
  if (j.contains("flags") && j["flags"].is_array())
    for (const auto& f : j["flags"])
      if (f.is_string()) out.flags.push_back(f.get<std::string>());
  return std::nullopt;
}

std::optional<DecodeError> split_estimate_batch(const std::string& text, std::vector<std::string>& out) {
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("estimates") || !j["estimates"].is_array())
    return DecodeError{"estimates", "the answer has no estimates array", false};
  out.clear();
  for (const auto& e : j["estimates"]) out.push_back(e.dump());
  return std::nullopt;
}

}  // namespace wikaf::app

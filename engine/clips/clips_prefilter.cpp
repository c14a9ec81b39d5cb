// The CLIPS bridge: the only file that includes clips.h (see clips_prefilter.hpp).
#include <sched.h>

#include "engine/clips/clips_prefilter.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <mutex>
#include <optional>
#include <sstream>
#include <set>
#include <string>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#include "engine/clips/clips_sandbox.hpp"
#include "engine/prefilter_features.hpp"
#include "engine/units.hpp"

extern "C" {
#include <clips/clips.h>
}

namespace wikaf::clips {

namespace {

using engine::PrefilterInput;
using engine::PrefilterOutput;
using engine::Verdict;

constexpr const char* kCaptureRouter = "wikaf-capture";
constexpr const char* kSourceRouter = "wikaf-rule-source";
constexpr int kSlots = engine::kSensorSlots;

std::atomic<std::uint64_t> g_next_generation{1};
std::atomic<std::uint64_t> g_live_environments{0};

std::string read_text(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw RuleBaseError({LoadError{path.string(), 0, "cannot open the file"}});
  std::ostringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string fnv1a_hex(const std::vector<std::pair<std::string, std::string>>& sources) {
  std::uint64_t h = 1469598103934665603ull;
  auto mix = [&h](const std::string& s) {
    for (unsigned char c : s) {
      h ^= c;
      h *= 1099511628211ull;
    }
    h ^= 0xff;
    h *= 1099511628211ull;
  };
  for (const auto& [name, text] : sources) {
    mix(name);
    mix(text);
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

/// Runs f (one CLIPS call, nothing of ours with a destructor in it) with `w`'s jump armed: false
/// if an allocation over the hard memory ceiling abandoned it (the environment is then unusable).
template <class F>
bool guarded(sandbox::Watch& w, F&& f) {
  std::jmp_buf jump;
  if (setjmp(jump) != 0) {
    w.jump = nullptr;
    return false;
  }
  w.jump = &jump;
  f();
  w.jump = nullptr;
  return true;
}

std::string trim(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
  std::size_t i = 0;
  while (i < s.size() && (s[i] == '\n' || s[i] == '\r' || s[i] == ' ')) ++i;
  return s.substr(i);
}

}  // namespace

// ---- errors -----------------------------------------------------------------------------------

std::string LoadError::to_string() const {
  std::string s = file.empty() ? std::string("rule base") : file;
  if (line > 0) s += ":" + std::to_string(line);
  return s + ": " + message;
}

namespace {
std::string join_errors(const std::vector<LoadError>& errors) {
  std::string s;
  for (const LoadError& e : errors) {
    if (!s.empty()) s += "\n";
    s += e.to_string();
  }
  return s;
}
}  // namespace

RuleBaseError::RuleBaseError(std::vector<LoadError> errors)
    : std::runtime_error("the rule base does not load:\n" + join_errors(errors)), errors_(std::move(errors)) {}

std::string LoadResult::error_text() const { return join_errors(errors); }

std::vector<std::filesystem::path> rule_files(const std::filesystem::path& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw RuleBaseError({LoadError{dir.string(), 0, "not a directory"}});
  std::vector<fs::path> files;
  const fs::path order = dir / "load-order.txt";
  if (fs::exists(order, ec)) {
    std::istringstream in(read_text(order));
    std::string line;
    long line_no = 0;
    std::vector<LoadError> errors;
    while (std::getline(in, line)) {
      ++line_no;
      if (auto hash = line.find('#'); hash != std::string::npos) line.erase(hash);
      line = trim(line);
      if (line.empty()) continue;
      const fs::path p = dir / line;
      if (!fs::is_regular_file(p, ec)) {
        errors.push_back({order.string(), line_no, "lists '" + line + "', which does not exist"});
        continue;
      }
      files.push_back(p);
    }
    if (!errors.empty()) throw RuleBaseError(errors);
  } else {
    for (const auto& entry : fs::directory_iterator(dir, ec)) {
      if (entry.is_regular_file() && entry.path().extension() == ".clp") files.push_back(entry.path());
    }
    std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) {
      const bool ta = a.filename() == "templates.clp", tb = b.filename() == "templates.clp";
      if (ta != tb) return ta;
      return a.filename() < b.filename();
    });
  }
  if (files.empty()) throw RuleBaseError({LoadError{dir.string(), 0, "no .clp files"}});
  return files;
}

// ---- the rule base (shared by all threads) ----------------------------------------------------

namespace {
class Env;
}  // namespace

struct ClipsPrefilter::Impl {
  std::vector<std::filesystem::path> files;
  std::vector<std::pair<std::string, std::string>> sources;  // path as loaded, text
  std::string version;
  std::uint64_t generation = 0;
  Options options;
  mutable std::atomic<std::uint64_t> runtime_errors{0};
  mutable std::atomic<std::uint64_t> environments{0};
  std::vector<std::string> unfilled_input_slots;
  /// The environments not in use, on one shelf per CPU, the one given back last at the back: an
  /// epoch takes the one given back last on its CPU (its rule network most likely still in that
  /// CPU's caches), else one from another CPU's shelf, else a new one. Shared by every thread: as
  /// many exist as epochs were ever judged at once, not one per thread that judged one.
  struct Shelf {
    std::mutex mutex;
    std::vector<std::unique_ptr<Env>> idle;
  };
  mutable std::vector<Shelf> shelves = std::vector<Shelf>(shelf_count());
  static std::size_t shelf_count() { return std::max(1u, std::thread::hardware_concurrency()); }
  /// At most two environments per CPU exist at once (each holds about 2 MB, most of it CLIPS's
  /// hash tables): an epoch that finds none idle and the pool full waits until one is given back.
  /// More could not run at once anyway; without the bound, handler threads preempted inside CLIPS
  /// made a new one each (12 under 10,000 WebSocket sessions).
  std::size_t max_environments = 2 * shelf_count();
  mutable std::atomic<std::size_t> alive{0};  ///< this rule base's environments, leased or idle
  mutable std::atomic<int> waiting{0};        ///< epochs waiting for one
  mutable std::mutex wait_mutex;
  mutable std::condition_variable given_back;
  mutable std::uint64_t given_back_count = 0;  ///< under wait_mutex
  /// After an environment was given back (or dropped): wakes one waiting epoch, if any. An epoch
  /// counts itself waiting before it looks at the shelves a last time, so none is missed.
  void wake_one() const {
    if (waiting.load() == 0) return;
    {
      std::lock_guard lock(wait_mutex);
      ++given_back_count;
    }
    given_back.notify_one();
  }
  /// The shelf of the CPU the calling thread runs on.
  Shelf& shelf() const {
    const int cpu = sched_getcpu();
    return shelves[cpu < 0 ? 0 : static_cast<std::size_t>(cpu) % shelves.size()];
  }
};

namespace {

// ---- one CLIPS environment --------------------------------------------------------------------

struct Tmpl {
  void* ptr = nullptr;
  std::unordered_map<std::string, int> index;  // slot name -> 0-based field index
  /// Every slot's default when each is a constant (a single-field slot with a static default, or
  /// none, which CLIPS derives from the constraints): a new fact starts as a copy of these, and
  /// EnvAssignFactSlotDefaults (a slot-by-slot walk with a call per unset slot) is not needed.
  /// Empty if some slot has a dynamic default, no default or is a multislot: then CLIPS fills them.
  std::vector<struct field> defaults;
  std::set<std::string> offered;  ///< the slots the bridge fills (input_slot asked for them)
};

struct AnswerFold;

class Env {
 public:
  /// Builds an environment from the rule base's texts; on failure returns null and fills errors.
  static std::unique_ptr<Env> create(const ClipsPrefilter::Impl& rb, std::vector<LoadError>& errors);
  ~Env() {
    if (env_ && abandoned_) sandbox::forget_abandoned_frames(env_);
    if (env_) DestroyEnvironment(env_);
    --g_live_environments;
  }
  Env(const Env&) = delete;
  Env& operator=(const Env&) = delete;

  /// "template.slot" for each slot of an input template that the bridge does not fill.
  std::vector<std::string> unfilled_input_slots() const;
  /// Entries in CLIPS's fact hash table (see the wrapped duplicate check at the end of this file).
  std::size_t hashed_facts() const {
    const struct factsData* d = FactData(env_);
    std::size_t n = 0;
    for (unsigned long i = 0; i < d->FactHashTableSize; ++i)
      for (const struct factHashEntry* e = d->FactHashTable[i]; e; e = e->next) ++n;
    return n;
  }
  /// True after an evaluation was stopped by the sandbox's watch: the environment is not used again.
  bool broken() const { return broken_; }
  /// Runs the rules on one epoch and merges their answer into `out` (the a priori decisions).
  /// Returns false (and the error text) on a runtime error.
  bool run(const PrefilterInput& in, PrefilterOutput& out, const ClipsPrefilter::Options& options, std::string& error);

 private:
  Env() { ++g_live_environments; }

  // One epoch's input facts, copied from the input, its a priori decisions and its features
  // (engine/prefilter_features.hpp); each returns null, or what could not be asserted.
  const char* assert_inputs(const PrefilterInput& in, const PrefilterOutput& apriori,
                            const engine::PrefilterFeatures& ft, const ClipsPrefilter::Options& options);
  const char* assert_epoch(const PrefilterInput& in, const PrefilterOutput& apriori,
                           const engine::PrefilterFeatures& ft, const ClipsPrefilter::Options& options);
  const char* assert_gnss_fixes(const PrefilterInput& in, const PrefilterOutput& apriori,
                                const engine::PrefilterFeatures& ft);
  const char* assert_compass_readings(const PrefilterInput& in, const PrefilterOutput& apriori,
                                      const engine::PrefilterFeatures& ft);
  const char* assert_context(const PrefilterInput& in, const ClipsPrefilter::Options& options);
  const char* assert_prediction(const engine::Prediction& pr);
  const char* assert_situation(const engine::Situation& s);
  /// Runs the rules on the asserted facts; false (and the error text) on a runtime error or a loop.
  bool infer(const ClipsPrefilter::Options& options, std::string& error);
  /// Reads the rules' verdicts, flags, reasons and situation back into out (the a priori
  /// decisions): see VerdictFold. False (and the error text) on a verdict the bridge cannot read.
  bool read_answer(const PrefilterInput& in, const engine::PrefilterFeatures& ft, PrefilterOutput& out,
                   std::string& error);
  bool fold_verdict(struct fact* fact, AnswerFold& fold, PrefilterOutput& out, std::string& error) const;
  void read_situation(struct fact* f, engine::Situation& s) const;

  // router and parser callbacks
  static int router_query(void* env, const char* logical_name);
  static int router_print(void* env, const char* logical_name, const char* text);
  static void parser_error(void* env, const char* file, const char* warning, const char* error, long line);

  bool resolve(std::vector<LoadError>& errors);
  bool resolve_template(Tmpl& t, const char* name, std::vector<LoadError>& errors);
  int slot(const Tmpl& t, const std::string& name, std::vector<LoadError>& errors) const;
  /// The index of an input slot, or -1 if the template does not declare it (then it is not written).
  int input_slot(Tmpl& t, const std::string& name);
  void* symbol(const char* name);
  /// The symbol of the device profile (the last one asked for is kept: an environment serves one
  /// ClipsPrefilter, so it is the same epoch after epoch).
  /// The engine's base profile, paper-table1 (or the older name default), is the rule base's own
  /// base: the default of the epoch template's profile slot (paper-table1 in rules/, default in
  /// rule bases written before the two were named alike, which a service may have stored).
  void* profile_symbol(const std::string& profile) {
    if (!profile_symbol_ || profile != profile_name_) {
      const bool base = profile == "paper-table1" || profile == "default";
      profile_symbol_ = symbol(base && !base_profile_.empty() ? base_profile_.c_str() : profile.c_str());
      profile_name_ = profile;
    }
    return profile_symbol_;
  }
  /// The symbol of a GNSS class or gait (engine::to_string), looked up once per value.
  template <typename E, std::size_t N>
  void* enum_symbol(std::array<void*, N>& table, E value) {
    const auto i = static_cast<std::size_t>(value);
    if (i >= N) return symbol(engine::to_string(value));
    if (!table[i]) table[i] = symbol(engine::to_string(value));
    return table[i];
  }
  void mark_baseline();
  void clear_epoch_facts();

  /// A new fact of an input template, its slots at their defaults where the template allows
  /// (see Tmpl::defaults); assert_fact fills the rest.
  struct fact* new_fact(const Tmpl& t) {
    struct fact* f = static_cast<struct fact*>(EnvCreateFact(env_, t.ptr));
    if (f && !t.defaults.empty())
      std::memcpy(f->theProposition.theFields, t.defaults.data(), t.defaults.size() * sizeof(struct field));
    return f;
  }
  void compute_defaults(Tmpl& t);

  // fact writing (fields are written by index, as EnvPutFactSlot does after its name lookup)
  // An index of -1 is a slot the rule base's template does not declare: nothing to write.
  void put_number(struct fact* f, int i, double v) {
    if (i < 0) return;
    f->theProposition.theFields[i].type = FLOAT;
    f->theProposition.theFields[i].value = float_node(v);
  }
  /// The CLIPS float node of v. The bridge keeps the nodes of values it has written more than
  /// once in a small table of its own, by bit pattern, each with one count of ours: many values
  /// repeat from epoch to epoch (sigmas, accuracies, dt, step length), and for those CLIPS's
  /// EnvAddDouble (a byte-wise hash and a bucket search) and the freeing and re-allocating of the
  /// node with each epoch's facts are skipped. A value seen for the first time (positions,
  /// distances, test values: about 25 of an epoch's floats are new) is only noted in its table
  /// entry and gets no count of ours: its node goes with the last fact that holds it, and neither
  /// holding it nor pushing it out of the table later costs anything. The node is the one CLIPS
  /// itself would return: it stays in CLIPS's float table while a fact or the bridge holds it,
  /// and EnvAddDouble finds a value by its bits' hash. An uncounted node cannot go before its fact
  /// is asserted: run() holds a garbage-collection lock for the whole epoch. A node pushed out of
  /// the table keeps our count until the end of the epoch (release_evicted_floats), so whatever
  /// the rules retract or modify, no node a fact of this epoch holds is freed under us.
  void* float_node(double v) {
    // A NaN never equals itself, so CLIPS gives each one a node of its own; keyed by bits, the
    // table would make two NaN slots eq. Not that one should reach here: not finite, not cached.
    if (!std::isfinite(v)) {
      void* hn = EnvAddDouble(env_, v);
      IncrementFloatCount(hn);
      evicted_floats_.push_back(hn);  // released at the end of the epoch, as an evicted node
      return hn;
    }
    std::uint64_t bits;
    std::memcpy(&bits, &v, sizeof bits);
    FloatSet& set = float_cache_[(bits * 0x9E3779B97F4A7C15ull) >> (64 - kFloatCacheBits)];
    for (unsigned char w = 0; w < 2; ++w) {
      if (set.way[w].hn && set.way[w].bits == bits) {
        set.recent = w;
        return set.way[w].hn;
      }
    }
    void* hn = EnvAddDouble(env_, v);
    if (!set.seen_valid || set.seen != bits) {  // first sighting (here): note it, keep nothing
      set.seen = bits;
      set.seen_valid = true;
      return hn;
    }
    // Seen again: kept in place of the entry used less recently (two values that recur in every
    // epoch and land in the same set both stay).
    const unsigned char victim = set.recent ^ 1;
    FloatEntry& e = set.way[victim];
    IncrementFloatCount(hn);
    if (e.hn) evicted_floats_.push_back(e.hn);
    e.bits = bits;
    e.hn = hn;
    set.recent = victim;
    return hn;
  }
  void release_evicted_floats();
  void put_integer(struct fact* f, int i, long long v) {
    if (i < 0) return;
    f->theProposition.theFields[i].type = INTEGER;
    f->theProposition.theFields[i].value = integer_node(v);
  }
  /// The CLIPS integer node of v: small integers (slots, counts of rejections, satellites, steps
  /// per epoch) are kept with a count of ours for the environment's lifetime, so that they are
  /// not looked up by EnvAddLong epoch by epoch; others are looked up every time.
  void* integer_node(long long v) {
    if (v < kSmallIntegerMin || v >= kSmallIntegerMin + static_cast<long long>(small_integers_.size()))
      return EnvAddLong(env_, v);
    void*& hn = small_integers_[static_cast<std::size_t>(v - kSmallIntegerMin)];
    if (!hn) {
      hn = EnvAddLong(env_, v);
      IncrementIntegerCount(hn);
    }
    return hn;
  }
  void put_symbol(struct fact* f, int i, void* sym) {
    if (i < 0) return;
    f->theProposition.theFields[i].type = SYMBOL;
    f->theProposition.theFields[i].value = sym;
  }
  void put_bool(struct fact* f, int i, bool b) { put_symbol(f, i, b ? sym_yes_ : sym_no_); }
  /// v where it is set, else the slot keeps its default.
  void put_if(struct fact* f, int i, const std::optional<double>& v) {
    if (v) put_number(f, i, *v);
  }
  /// v where it is set and finite, else nil.
  void put_optional(struct fact* f, int i, const std::optional<double>& v) {
    if (v && std::isfinite(*v))
      put_number(f, i, *v);
    else
      put_symbol(f, i, sym_nil_);
  }
  bool assert_fact(struct fact* f, const Tmpl& t);

  std::string symbol_slot(struct fact* f, int i) const;
  double number_slot(struct fact* f, int i, double fallback) const;
  long long integer_slot(struct fact* f, int i, long long fallback) const;

  void* env_ = nullptr;
  sandbox::Watch* watch_ = nullptr;  // armed during run()
  bool broken_ = false;
  bool abandoned_ = false;  // left by the watch's jump (see sandbox::forget_abandoned_frames)
  std::string captured_;    // werror / wwarning output since the last clear
  std::vector<LoadError>* load_errors_ = nullptr;
  std::string current_file_;

  Tmpl epoch_, gnss_fix_, compass_reading_;
  Tmpl context_, prediction_, situation_, verdict_, flag_, reason_;
  void *sym_yes_ = nullptr, *sym_no_ = nullptr, *sym_nil_ = nullptr;
  std::unordered_map<std::string, void*> symbols_;
  std::string profile_name_;
  void* profile_symbol_ = nullptr;
  std::string base_profile_;                 ///< the epoch template's default profile ("" if it has none)
  std::array<void*, 4> class_symbols_{};     // engine::GnssClass
  std::array<void*, 3> gait_symbols_{};      // engine::Gait
  std::array<void*, 4> vertical_symbols_{};  // engine::Vertical

  // epoch slots
  int e_id_ = 0, e_t_ = 0, e_dt_ = 0;
  std::array<std::array<int, 3>, kSlots> e_g_{};  // present y x
  std::array<std::array<int, 2>, kSlots> e_c_{};  // present az
  std::array<std::array<int, 4>, kSlots> e_b_{};  // present p sigma change
  int e_steps_ = 0, e_steps_count_ = 0, e_steps_delta_ = 0, e_cadence_ = 0, e_step_length_ = 0, e_steps_sigma_ = 0,
      e_step_d_ = 0, e_v_speed_ = 0;
  // gnss-fix
  int gf_r_ = 0, gf_acc_ = 0, gf_sigma_ = 0, gf_sats_ = 0, gf_hdop_ = 0, gf_speed_ = 0, gf_course_ = 0, gf_rej_ = 0,
      gf_la_ = 0, gf_la_prev_ = 0, gf_steps_diff_ = 0, gf_la_age_ = 0, gf_la_d_ = 0, gf_rel_sigma_ = 0, gf_lf_d_ = 0,
      gf_innov_t_ = 0, gf_innov_d_ = 0;
  int e_profile_ = -1, e_step_sigma_ = -1, e_predicted_ = -1;  // context and prediction in the epoch
  int e_gp_d_ = 0, e_gp_t_ = 0, e_cp_diff_ = 0, e_cp_sigma_ = 0, e_cp_z_ = 0;
  // compass-reading
  int cr_s_ = 0, cr_h_ = 0, cr_sigma_ = 0, cr_field_ = 0, cr_moved_ = 0, cr_e_pred_ = 0, cr_z_pred_ = 0,
      cr_off_sigma_ = 0, cr_course_r_ = 0, cr_course_speed_ = 0, cr_e_course_ = 0, cr_lag_error_ = 0;
  // context slots
  int x_profile_ = 0, x_epochs_ = 0, x_last_t_ = 0, x_pref_ = 0, x_lsteps_ = 0, x_step_sigma_ = 0;
  // prediction slots
  int p_valid_ = 0, p_y_ = 0, p_x_ = 0, p_cyy_ = 0, p_cyx_ = 0, p_cxx_ = 0, p_heading_ = 0, p_heading_sigma_ = 0,
      p_speed_ = 0, p_speed_sigma_ = 0;
  // situation slots
  int s_class_ = 0, s_magnetic_ = 0, s_standstill_ = 0, s_gait_ = 0;
  int s_vertical_ = -1;  // optional: a rule base written before it has no vertical situation
  // verdict, flag, reason slots
  int v_sensor_ = 0, v_slot_ = 0, v_verdict_ = 0, v_sigma_ = 0, v_escape_ = 0, v_code_ = 0, v_rule_ = 0, v_text_ = 0;
  int f_code_ = 0, f_rule_ = 0, f_reading_ = 0, f_text_ = 0;
  int r_code_ = 0, r_rule_ = 0, r_reading_ = 0, r_text_ = 0;

  long long baseline_index_ = 0;  // facts up to this index are the rule base's own (deffacts)
  std::size_t baseline_count_ = 0;
  std::vector<void*> scratch_;
  struct FloatEntry {
    std::uint64_t bits = 0;
    void* hn = nullptr;  // one count of ours
  };
  struct FloatSet {  // two entries per hash value
    std::array<FloatEntry, 2> way{};
    std::uint64_t seen = 0;  // the last value that missed here (kept once it is seen again)
    bool seen_valid = false;
    unsigned char recent = 0;  // the way used last
  };
  static constexpr long long kSmallIntegerMin = -16;
  std::array<void*, 256> small_integers_{};  // each with one count of ours
  static constexpr int kFloatCacheBits = 9;
  std::array<FloatSet, std::size_t{1} << kFloatCacheBits> float_cache_{};
  std::vector<void*> evicted_floats_;  // pushed out of float_cache_ in this epoch, still counted
};

void Env::release_evicted_floats() {
  for (void* hn : evicted_floats_) DecrementFloatCount(env_, static_cast<FLOAT_HN*>(hn));
  evicted_floats_.clear();
}

void Env::compute_defaults(Tmpl& t) {
  t.defaults.clear();
  auto* d = static_cast<struct deftemplate*>(t.ptr);
  if (!d || d->implied) return;
  std::vector<struct field> row;
  for (struct templateSlot* s = d->slotList; s; s = s->next) {
    if (s->multislot || s->noDefault || s->defaultDynamic) return;  // CLIPS fills these fact by fact
    DATA_OBJECT v;
    if (!DeftemplateSlotDefault(env_, d, s, &v, FALSE)) return;
    if (v.type == MULTIFIELD) return;
    struct field fld;
    fld.type = static_cast<unsigned short>(v.type);
    fld.value = v.value;
    row.push_back(fld);
  }
  if (row.size() != d->numberOfSlots) return;
  // The defaults stay alive as long as the environment: one count of ours on each.
  for (const struct field& fld : row) AtomInstall(env_, fld.type, fld.value);
  t.defaults = std::move(row);
}

int Env::router_query(void* env, const char* logical_name) {
  (void)env;
  static constexpr const char* kNames[] = {"werror", "wwarning", "wdisplay", "wdialog", "wtrace", "stdout", "t"};
  for (const char* n : kNames) {
    if (std::strcmp(logical_name, n) == 0) return TRUE;
  }
  return FALSE;
}

int Env::router_print(void* env, const char* logical_name, const char* text) {
  auto* self = static_cast<Env*>(GetEnvironmentContext(env));
  // Errors and warnings are kept for the caller; anything else a rule prints is dropped (a
  // prefilter in a server never writes to stdout).
  if (self && (std::strcmp(logical_name, "werror") == 0 || std::strcmp(logical_name, "wwarning") == 0)) {
    if (self->captured_.size() < 16384) self->captured_ += text;
  }
  return TRUE;
}

void Env::parser_error(void* env, const char* file, const char* warning, const char* error, long line) {
  (void)warning;
  auto* self = static_cast<Env*>(GetEnvironmentContext(env));
  if (!self || !self->load_errors_ || !error || !*error) return;
  self->load_errors_->push_back({file && *file ? std::string(file) : self->current_file_, line, trim(error)});
}

std::unique_ptr<Env> Env::create(const ClipsPrefilter::Impl& rb, std::vector<LoadError>& errors) {
  std::unique_ptr<Env> e(new Env());
  e->env_ = CreateEnvironment();
  if (!e->env_) {
    errors.push_back({"", 0, "CLIPS could not create an environment (out of memory?)"});
    return nullptr;
  }
  SetEnvironmentContext(e->env_, e.get());
  sandbox::restrict_environment(e->env_);  // before any rule file: the allow-list and the watch
  sandbox::Watch watch(e->env_, rb.options.load_deadline_s, rb.options.memory_ceiling_bytes);
  // Every epoch's facts are new: duplicates are allowed, and then the bridge skips CLIPS's fact hash
  // table (see the wrapped duplicate check at the end of this file). The facts the new environment
  // has already (one) are retracted first, while CLIPS still takes them out of that table (EnvReset
  // asserts the initial fact again). So no fact of an environment of ours is ever in the table.
  while (void* f = EnvGetNextFact(e->env_, nullptr)) EnvRetract(e->env_, f);
  EnvSetFactDuplication(e->env_, TRUE);
  EnvAddRouter(e->env_, const_cast<char*>(kCaptureRouter), 40, router_query, router_print, nullptr, nullptr, nullptr);
  EnvSetParserErrorCallback(e->env_, parser_error);
  e->load_errors_ = &errors;
  const std::size_t errors_before = errors.size();
  for (const auto& [path, text] : rb.sources) {
    e->current_file_ = path;
    e->captured_.clear();
    const std::size_t before = errors.size();
    OpenStringSource(e->env_, kSourceRouter, text.c_str(), 0);
    EnvSetParsingFileName(e->env_, path.c_str());
    int ok = 0;
    void* env = e->env_;
    if (!guarded(watch, [&ok, env] { ok = LoadConstructsFromLogicalName(env, kSourceRouter); })) {
      errors.push_back({path, 0, "loading stopped: " + watch.tripped()});
      e->load_errors_ = nullptr;
      e->broken_ = e->abandoned_ = true;
      return nullptr;
    }
    CloseStringSource(e->env_, kSourceRouter);
    EnvSetParsingFileName(e->env_, nullptr);
    if (!watch.tripped().empty()) {
      errors.push_back({path, 0, "loading stopped: " + watch.tripped()});
      break;
    }
    if (!ok && errors.size() == before) {
      errors.push_back({path, 0, e->captured_.empty() ? "CLIPS reported an error" : trim(e->captured_)});
    }
  }
  e->load_errors_ = nullptr;
  e->current_file_.clear();
  if (errors.size() != errors_before) return nullptr;
  for (const std::string& problem : sandbox::check_constructs(e->env_)) errors.push_back({"", 0, problem});
  if (errors.size() != errors_before) return nullptr;
  e->captured_.clear();
  void* env = e->env_;
  if (!guarded(watch, [env] { EnvReset(env); })) {  // asserts the deffacts (the sigma table)
    e->broken_ = e->abandoned_ = true;
    errors.push_back({"", 0, "asserting the deffacts stopped: " + watch.tripped()});
    return nullptr;
  }
  if (!watch.tripped().empty()) {
    errors.push_back({"", 0, "asserting the deffacts stopped: " + watch.tripped()});
    return nullptr;
  }
  if (!e->captured_.empty()) {
    errors.push_back({"", 0, "error while asserting the rule base's deffacts: " + trim(e->captured_)});
    return nullptr;
  }
  if (!e->resolve(errors)) return nullptr;
  e->mark_baseline();
  return e;
}

bool Env::resolve_template(Tmpl& t, const char* name, std::vector<LoadError>& errors) {
  t.ptr = EnvFindDeftemplate(env_, name);
  if (!t.ptr) {
    errors.push_back({"templates.clp", 0, std::string("the rule base defines no deftemplate '") + name + "'"});
    return false;
  }
  int i = 0;
  for (auto* s = static_cast<struct deftemplate*>(t.ptr)->slotList; s; s = s->next, ++i) {
    t.index[ValueToString(s->slotName)] = i;
  }
  return true;
}

int Env::slot(const Tmpl& t, const std::string& name, std::vector<LoadError>& errors) const {
  auto it = t.index.find(name);
  if (it == t.index.end()) {
    errors.push_back(
        {"templates.clp", 0,
         std::string("deftemplate '") + EnvGetDeftemplateName(env_, t.ptr) + "' lacks the slot '" + name + "'"});
    return 0;
  }
  return it->second;
}

int Env::input_slot(Tmpl& t, const std::string& name) {
  t.offered.insert(name);
  auto it = t.index.find(name);
  return it == t.index.end() ? -1 : it->second;
}

std::vector<std::string> Env::unfilled_input_slots() const {
  std::vector<std::string> out;
  for (auto [t, name] : {std::pair{&epoch_, "epoch"},
                         {&gnss_fix_, "gnss-fix"},
                         {&compass_reading_, "compass-reading"},
                         {&context_, "context"},
                         {&prediction_, "prediction"}}) {
    if (!t->ptr) continue;
    std::vector<std::string> mine;
    for (const auto& [slot_name, index] : t->index)
      if (!t->offered.count(slot_name)) mine.push_back(std::string(name) + "." + slot_name);
    std::sort(mine.begin(), mine.end());
    out.insert(out.end(), mine.begin(), mine.end());
  }
  return out;
}

void* Env::symbol(const char* name) {
  auto it = symbols_.find(name);
  if (it != symbols_.end()) return it->second;
  void* s = EnvAddSymbol(env_, name);
  IncrementSymbolCount(s);  // keep it alive for the environment's lifetime
  symbols_.emplace(name, s);
  return s;
}

bool Env::resolve(std::vector<LoadError>& errors) {
  const std::size_t before = errors.size();
  bool ok = true;
  for (auto [t, name] : {std::pair{&epoch_, "epoch"},
                         {&gnss_fix_, "gnss-fix"},
                         {&compass_reading_, "compass-reading"},
                         {&situation_, "situation"},
                         {&verdict_, "verdict"},
                         {&flag_, "flag"},
                         {&reason_, "reason"}}) {
    ok = resolve_template(*t, name, errors) && ok;
  }
  if (!ok) return false;
  DATA_OBJECT base;
  if (EnvDeftemplateSlotDefaultValue(env_, epoch_.ptr, "profile", &base) && GetType(base) == SYMBOL)
    base_profile_ = ValueToString(GetValue(base));
  // Optional: a rule base may keep what the session knows and the prediction in slots of the
  // epoch instead (one fact fewer to assert and retract per epoch); these facts are asserted only
  // if their templates exist.
  for (auto [t, name] : {std::pair{&context_, "context"}, {&prediction_, "prediction"}}) {
    t->ptr = EnvFindDeftemplate(env_, name);
    if (t->ptr) resolve_template(*t, name, errors);
  }

  e_id_ = input_slot(epoch_, "id");
  e_t_ = input_slot(epoch_, "t");
  e_dt_ = input_slot(epoch_, "dt");
  for (int s = 0; s < kSlots; ++s) {
    const std::string n = std::to_string(s);
    e_g_[s] = {input_slot(epoch_, "g" + n), input_slot(epoch_, "g" + n + "-y"), input_slot(epoch_, "g" + n + "-x")};
    e_c_[s] = {input_slot(epoch_, "c" + n), input_slot(epoch_, "c" + n + "-az")};
    e_b_[s] = {input_slot(epoch_, "b" + n), input_slot(epoch_, "b" + n + "-p"), input_slot(epoch_, "b" + n + "-sigma"),
               input_slot(epoch_, "b" + n + "-change")};
  }
  e_steps_ = input_slot(epoch_, "steps");
  e_steps_count_ = input_slot(epoch_, "steps-count");
  e_steps_delta_ = input_slot(epoch_, "steps-delta");
  e_cadence_ = input_slot(epoch_, "cadence");
  e_step_length_ = input_slot(epoch_, "step-length");
  e_steps_sigma_ = input_slot(epoch_, "steps-sigma");
  e_step_d_ = input_slot(epoch_, "step-d");
  e_v_speed_ = input_slot(epoch_, "v-speed");

  gf_r_ = input_slot(gnss_fix_, "r");
  gf_acc_ = input_slot(gnss_fix_, "acc");
  gf_sigma_ = input_slot(gnss_fix_, "sigma");
  gf_sats_ = input_slot(gnss_fix_, "sats");
  gf_hdop_ = input_slot(gnss_fix_, "hdop");
  gf_speed_ = input_slot(gnss_fix_, "speed");
  gf_course_ = input_slot(gnss_fix_, "course");
  gf_rej_ = input_slot(gnss_fix_, "rej");
  gf_la_ = input_slot(gnss_fix_, "la");
  gf_la_age_ = input_slot(gnss_fix_, "la-age");
  gf_la_prev_ = input_slot(gnss_fix_, "la-prev");
  gf_steps_diff_ = input_slot(gnss_fix_, "steps-diff");
  gf_la_d_ = input_slot(gnss_fix_, "la-d");
  gf_rel_sigma_ = input_slot(gnss_fix_, "rel-sigma");
  gf_lf_d_ = input_slot(gnss_fix_, "lf-d");
  gf_innov_t_ = input_slot(gnss_fix_, "innov-t");
  gf_innov_d_ = input_slot(gnss_fix_, "innov-d");
  e_gp_d_ = input_slot(epoch_, "g-pair-d");
  e_gp_t_ = input_slot(epoch_, "g-pair-t");
  e_cp_diff_ = input_slot(epoch_, "c-pair-diff");
  e_cp_sigma_ = input_slot(epoch_, "c-pair-sigma");
  e_cp_z_ = input_slot(epoch_, "c-pair-z");
  cr_s_ = input_slot(compass_reading_, "s");
  cr_h_ = input_slot(compass_reading_, "h");
  cr_sigma_ = input_slot(compass_reading_, "sigma");
  cr_field_ = input_slot(compass_reading_, "field");
  cr_moved_ = input_slot(compass_reading_, "moved");
  cr_e_pred_ = input_slot(compass_reading_, "e-pred");
  cr_z_pred_ = input_slot(compass_reading_, "z-pred");
  cr_off_sigma_ = input_slot(compass_reading_, "off-sigma");
  cr_course_r_ = input_slot(compass_reading_, "course-r");
  cr_course_speed_ = input_slot(compass_reading_, "course-speed");
  cr_e_course_ = input_slot(compass_reading_, "e-course");
  cr_lag_error_ = input_slot(compass_reading_, "lag-error");

  e_profile_ = input_slot(epoch_, "profile");
  e_step_sigma_ = input_slot(epoch_, "step-sigma");
  e_predicted_ = input_slot(epoch_, "predicted");
  x_profile_ = input_slot(context_, "profile");
  x_epochs_ = input_slot(context_, "epochs-seen");
  x_last_t_ = input_slot(context_, "last-t");
  x_pref_ = input_slot(context_, "p-ref");
  x_lsteps_ = input_slot(context_, "lsteps");
  x_step_sigma_ = input_slot(context_, "step-sigma");
  p_valid_ = input_slot(prediction_, "valid");
  p_y_ = input_slot(prediction_, "y");
  p_x_ = input_slot(prediction_, "x");
  p_cyy_ = input_slot(prediction_, "cyy");
  p_cyx_ = input_slot(prediction_, "cyx");
  p_cxx_ = input_slot(prediction_, "cxx");
  p_heading_ = input_slot(prediction_, "heading");
  p_heading_sigma_ = input_slot(prediction_, "heading-sigma");
  p_speed_ = input_slot(prediction_, "speed");
  p_speed_sigma_ = input_slot(prediction_, "speed-sigma");
  s_class_ = slot(situation_, "gnss-class", errors);
  s_magnetic_ = slot(situation_, "magnetic", errors);
  s_standstill_ = slot(situation_, "standstill", errors);
  s_gait_ = slot(situation_, "gait", errors);
  if (const auto it = situation_.index.find("vertical"); it != situation_.index.end()) s_vertical_ = it->second;
  v_sensor_ = slot(verdict_, "sensor", errors);
  v_slot_ = slot(verdict_, "slot", errors);
  v_verdict_ = slot(verdict_, "verdict", errors);
  v_sigma_ = slot(verdict_, "sigma", errors);
  v_escape_ = slot(verdict_, "escape", errors);
  v_code_ = slot(verdict_, "code", errors);
  v_rule_ = slot(verdict_, "rule", errors);
  v_text_ = slot(verdict_, "text", errors);
  f_code_ = slot(flag_, "code", errors);
  f_rule_ = slot(flag_, "rule", errors);
  f_reading_ = slot(flag_, "reading", errors);
  f_text_ = slot(flag_, "text", errors);
  r_code_ = slot(reason_, "code", errors);
  r_rule_ = slot(reason_, "rule", errors);
  r_reading_ = slot(reason_, "reading", errors);
  r_text_ = slot(reason_, "text", errors);

  sym_yes_ = symbol("yes");
  sym_no_ = symbol("no");
  sym_nil_ = symbol("nil");
  for (Tmpl* t : {&epoch_, &gnss_fix_, &compass_reading_, &context_, &prediction_, &situation_}) compute_defaults(*t);
  return errors.size() == before;
}

void Env::mark_baseline() {
  baseline_index_ = 0;
  baseline_count_ = 0;
  for (void* f = EnvGetNextFact(env_, nullptr); f; f = EnvGetNextFact(env_, f)) {
    baseline_index_ = std::max(baseline_index_, EnvFactIndex(env_, f));
    ++baseline_count_;
  }
}

void Env::clear_epoch_facts() {
  release_evicted_floats();
  scratch_.clear();
  std::size_t kept = 0;
  for (void* f = EnvGetNextFact(env_, nullptr); f; f = EnvGetNextFact(env_, f)) {
    if (EnvFactIndex(env_, f) > baseline_index_)
      scratch_.push_back(f);
    else
      ++kept;
  }
  if (kept != baseline_count_) {
    // A rule retracted or modified one of the rule base's own facts: start from a clean reset.
    EnvReset(env_);
    mark_baseline();
    return;
  }
  EnvIncrementGCLocks(env_);  // one garbage cleanup for all the retractions
  for (void* f : scratch_) EnvRetract(env_, f);
  EnvDecrementGCLocks(env_);
}

bool Env::assert_fact(struct fact* f, const Tmpl& t) {
  if (t.defaults.empty()) EnvAssignFactSlotDefaults(env_, f);
  // Asserting matches the rules' conditions: their test CEs run here, under the watch.
  void* env = env_;
  void* asserted = nullptr;
  if (!guarded(*watch_, [&asserted, env, f] { asserted = EnvAssert(env, f); })) {
    broken_ = abandoned_ = true;
    return false;
  }
  if (!watch_->tripped().empty()) broken_ = true;
  return asserted != nullptr && !broken_;
}

std::string Env::symbol_slot(struct fact* f, int i) const {
  const auto& field = f->theProposition.theFields[i];
  if (field.type == SYMBOL || field.type == STRING || field.type == INSTANCE_NAME) return ValueToString(field.value);
  if (field.type == INTEGER) return std::to_string(ValueToLong(field.value));
  if (field.type == FLOAT) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", ValueToDouble(field.value));
    return buf;
  }
  return "";
}

double Env::number_slot(struct fact* f, int i, double fallback) const {
  const auto& field = f->theProposition.theFields[i];
  if (field.type == FLOAT) return ValueToDouble(field.value);
  if (field.type == INTEGER) return static_cast<double>(ValueToLong(field.value));
  return fallback;
}

long long Env::integer_slot(struct fact* f, int i, long long fallback) const {
  const auto& field = f->theProposition.theFields[i];
  if (field.type == INTEGER) return ValueToLong(field.value);
  if (field.type == FLOAT) return std::llround(ValueToDouble(field.value));
  return fallback;
}

Verdict parse_verdict(const std::string& s, bool& ok) {
  ok = true;
  if (s == "accept") return Verdict::accept;
  if (s == "downweight") return Verdict::downweight;
  if (s == "reject") return Verdict::reject;
  ok = false;
  return Verdict::accept;
}

int verdict_severity(Verdict v) { return v == Verdict::reject ? 2 : v == Verdict::downweight ? 1 : 0; }

std::string reading_name(const std::string& sensor, long long slot) {
  if (sensor == "steps") return "steps";
  return sensor + "[" + std::to_string(slot) + "]";
}

/// The rules' verdicts on one reading, folded into one decision. Of the ordinary verdicts the
/// most severe wins, with the largest sigma of those that keep the reading (accept, downweight).
/// An escape verdict (a rule that lets a reading through despite the others, e.g. the GNSS gap
/// escape) overrides them all: the most severe escape verdict wins, a reject softened to a
/// downweight, with the largest escape sigma (never below the a priori sigma).
struct VerdictFold {
  int severity = -1;  // -1: no ordinary verdict
  double sigma = 0.0;
  bool escaped = false;
  Verdict escape_verdict = Verdict::accept;
  double escape_sigma = 0.0;

  void add(Verdict v, double verdict_sigma, bool escape) {
    if (escape) {
      escaped = true;
      if (verdict_severity(v) >= verdict_severity(escape_verdict))
        escape_verdict = v == Verdict::reject ? Verdict::downweight : v;
      escape_sigma = std::max(escape_sigma, verdict_sigma);
    } else {
      severity = std::max(severity, verdict_severity(v));
      if (v != Verdict::reject) sigma = std::max(sigma, verdict_sigma);
    }
  }

  /// Into the a priori decision d of a reading shown to the rules (a reading that was not shown
  /// keeps its a priori decision: reject where there is no reading).
  void apply(engine::ReadingDecision& d, bool present) const {
    if (!present) return;
    if (escaped) {
      d.verdict = escape_verdict;
      d.sigma = std::max(d.sigma, escape_sigma);
      return;
    }
    if (severity < 0) return;
    d.verdict = severity == 2 ? Verdict::reject : severity == 1 ? Verdict::downweight : Verdict::accept;
    if (sigma > 0.0) d.sigma = sigma;
  }
};

/// The folds of every reading of an epoch.
struct AnswerFold {
  std::array<VerdictFold, kSlots> gnss{}, compass{}, pressure{};
  VerdictFold steps;

  /// The fold of a verdict's reading, or null for an unknown sensor or slot.
  VerdictFold* of(const std::string& sensor, long long slot) {
    if (sensor == "steps") return &steps;
    if (slot < 0 || slot >= kSlots) return nullptr;
    if (sensor == "gnss") return &gnss[slot];
    if (sensor == "compass") return &compass[slot];
    if (sensor == "pressure") return &pressure[slot];
    return nullptr;
  }

  void apply(const PrefilterInput& in, const engine::PrefilterFeatures& ft, PrefilterOutput& out) const {
    for (int s = 0; s < kSlots; ++s) {
      gnss[s].apply(out.gnss[s], ft.gnss[s].present);
      compass[s].apply(out.compass[s], ft.compass[s].present);
      pressure[s].apply(out.pressure[s], ft.pressure[s].present);
    }
    steps.apply(out.steps, in.epoch.steps.has_value() && in.dt_s > 0.0);
  }
};

void add_flag(std::vector<std::string>& flags, const std::string& code) {
  if (!code.empty() && std::find(flags.begin(), flags.end(), code) == flags.end()) flags.push_back(code);
}

const char* Env::assert_epoch(const PrefilterInput& in, const PrefilterOutput& apriori,
                              const engine::PrefilterFeatures& ft, const ClipsPrefilter::Options& options) {
  const engine::Epoch& ep = in.epoch;
  struct fact* f = new_fact(epoch_);
  put_integer(f, e_id_, ep.seq);
  put_number(f, e_t_, ep.t_s);
  put_number(f, e_dt_, in.dt_s);
  put_symbol(f, e_profile_, profile_symbol(options.profile.empty() ? in.model.profile : options.profile));
  put_number(f, e_step_sigma_, in.model.steps.step_length_sigma_m);
  put_bool(f, e_predicted_, in.prediction.valid);
  for (int s = 0; s < kSlots; ++s) {
    const engine::GnssFixFeatures& g = ft.gnss[s];
    put_bool(f, e_g_[s][0], g.present);
    if (g.present) {
      put_number(f, e_g_[s][1], g.local->y_east_m);
      put_number(f, e_g_[s][2], g.local->x_north_m);
    }
    const engine::CompassFeatures& c = ft.compass[s];
    put_bool(f, e_c_[s][0], c.present);
    if (c.present) put_number(f, e_c_[s][1], c.raw->azimuth_rad);
    const engine::PressureFeatures& b = ft.pressure[s];
    put_bool(f, e_b_[s][0], b.present);
    if (b.present) {
      put_number(f, e_b_[s][1], b.raw->pressure_hpa);
      put_number(f, e_b_[s][2], apriori.pressure[s].sigma);
      put_if(f, e_b_[s][3], b.change_hpa);
    }
  }
  put_bool(f, e_steps_, ep.steps.has_value());
  if (ep.steps) {
    put_integer(f, e_steps_count_, ep.steps->count);
    if (ft.steps.delta) {
      put_integer(f, e_steps_delta_, *ft.steps.delta);
      put_if(f, e_step_d_, ft.steps.distance_m);
      put_if(f, e_cadence_, ft.steps.cadence_hz);
    }
  }
  put_number(f, e_step_length_, ft.steps.step_length_m);
  put_number(f, e_steps_sigma_, apriori.steps.sigma);
  put_optional(f, e_v_speed_, in.context.vertical_speed_mps);
  if (ft.gnss_pair) {
    put_number(f, e_gp_d_, ft.gnss_pair->distance_m);
    put_number(f, e_gp_t_, ft.gnss_pair->t);
  }
  if (ft.compass_pair) {
    put_number(f, e_cp_diff_, ft.compass_pair->difference_rad);
    put_number(f, e_cp_sigma_, ft.compass_pair->sigma_rad);
    put_number(f, e_cp_z_, ft.compass_pair->z);
  }
  return assert_fact(f, epoch_) ? nullptr : "could not assert the epoch fact";
}

const char* Env::assert_gnss_fixes(const PrefilterInput& in, const PrefilterOutput& apriori,
                                   const engine::PrefilterFeatures& ft) {
  for (int r = 0; r < kSlots; ++r) {
    const engine::GnssFixFeatures& g = ft.gnss[r];
    if (!g.present) continue;
    const engine::GnssFix* raw = g.raw;
    struct fact* f = new_fact(gnss_fix_);
    put_integer(f, gf_r_, r);
    put_number(f, gf_acc_, g.accuracy_m);
    put_number(f, gf_sigma_, apriori.gnss[r].sigma);
    if (raw && raw->satellites) put_integer(f, gf_sats_, *raw->satellites);
    if (raw) {
      put_optional(f, gf_hdop_, raw->hdop);
      put_optional(f, gf_speed_, raw->speed_mps);
      put_optional(f, gf_course_, raw->course_rad);
    }
    put_integer(f, gf_rej_, in.context.consecutive_gnss_rejections[r]);
    put_bool(f, gf_la_, g.last_accepted.has_value());
    if (const auto& la = g.last_accepted) {
      put_number(f, gf_la_age_, la->age_s);
      put_bool(f, gf_la_prev_, la->previous_epoch);
      put_if(f, gf_steps_diff_, la->steps_difference_m);
      put_number(f, gf_la_d_, la->distance_m);
      put_number(f, gf_rel_sigma_, la->relative_sigma_m);
    }
    put_if(f, gf_lf_d_, g.last_fix_distance_m);
    if (g.innovation) {
      put_number(f, gf_innov_t_, g.innovation->t);
      put_number(f, gf_innov_d_, g.innovation->distance_m);
    }
    if (!assert_fact(f, gnss_fix_)) return "could not assert a gnss-fix fact";
  }
  return nullptr;
}

const char* Env::assert_compass_readings(const PrefilterInput& in, const PrefilterOutput& apriori,
                                         const engine::PrefilterFeatures& ft) {
  for (int s = 0; s < kSlots; ++s) {
    const engine::CompassFeatures& c = ft.compass[s];
    if (!c.present) continue;
    struct fact* f = new_fact(compass_reading_);
    put_integer(f, cr_s_, s);
    put_number(f, cr_h_, c.heading_rad);
    put_number(f, cr_sigma_, apriori.compass[s].sigma);
    put_optional(f, cr_field_, c.raw->field_ut);
    put_if(f, cr_moved_, c.moved_rad);
    put_number(f, cr_lag_error_, in.context.compass_lag_error_rad[s]);
    if (c.prediction) {
      put_number(f, cr_e_pred_, c.prediction->error_rad);
      put_number(f, cr_z_pred_, c.prediction->z);
    }
    put_number(f, cr_off_sigma_, in.prediction.compass_offset_sigma_rad[s]);
    if (ft.course_receiver >= 0) {
      put_integer(f, cr_course_r_, ft.course_receiver);
      put_number(f, cr_course_speed_, *ft.gnss[ft.course_receiver].raw->speed_mps);
      put_if(f, cr_e_course_, c.course_error_rad);
    }
    if (!assert_fact(f, compass_reading_)) return "could not assert a compass-reading fact";
  }
  return nullptr;
}

const char* Env::assert_context(const PrefilterInput& in, const ClipsPrefilter::Options& options) {
  if (!context_.ptr) return nullptr;
  const engine::SessionKnowledge& cx = in.context;
  struct fact* f = new_fact(context_);
  put_symbol(f, x_profile_, profile_symbol(options.profile.empty() ? in.model.profile : options.profile));
  put_integer(f, x_epochs_, cx.epochs_seen);
  if (cx.epochs_seen > 0) put_number(f, x_last_t_, cx.last_epoch_t_s);
  put_optional(f, x_pref_, cx.reference_pressure_hpa);
  if (cx.last_step_count) put_integer(f, x_lsteps_, *cx.last_step_count);
  put_number(f, x_step_sigma_, in.model.steps.step_length_sigma_m);
  return assert_fact(f, context_) ? nullptr : "could not assert the context fact";
}

const char* Env::assert_prediction(const engine::Prediction& pr) {
  if (!prediction_.ptr) return nullptr;
  struct fact* f = new_fact(prediction_);
  put_bool(f, p_valid_, pr.valid);
  if (pr.valid) {
    put_number(f, p_y_, pr.y_east_m);
    put_number(f, p_x_, pr.x_north_m);
    put_number(f, p_cyy_, pr.cov_yy_m2);
    put_number(f, p_cyx_, pr.cov_yx_m2);
    put_number(f, p_cxx_, pr.cov_xx_m2);
    put_number(f, p_heading_, pr.heading_rad);
    put_number(f, p_heading_sigma_, pr.heading_sigma_rad);
    put_number(f, p_speed_, pr.speed_mps);
    put_number(f, p_speed_sigma_, pr.speed_sigma_mps);
  }
  return assert_fact(f, prediction_) ? nullptr : "could not assert the prediction fact";
}

const char* Env::assert_situation(const engine::Situation& s) {
  struct fact* f = new_fact(situation_);
  put_symbol(f, s_class_, enum_symbol(class_symbols_, s.gnss_class));
  put_bool(f, s_magnetic_, s.magnetic_disturbance);
  put_bool(f, s_standstill_, s.standstill);
  put_symbol(f, s_gait_, enum_symbol(gait_symbols_, s.gait));
  put_symbol(f, s_vertical_, enum_symbol(vertical_symbols_, s.vertical));
  return assert_fact(f, situation_) ? nullptr : "could not assert the situation fact";
}

const char* Env::assert_inputs(const PrefilterInput& in, const PrefilterOutput& apriori,
                               const engine::PrefilterFeatures& ft, const ClipsPrefilter::Options& options) {
  const char* e = assert_epoch(in, apriori, ft, options);
  if (!e) e = assert_gnss_fixes(in, apriori, ft);
  if (!e) e = assert_compass_readings(in, apriori, ft);
  if (!e) e = assert_context(in, options);
  if (!e) e = assert_prediction(in.prediction);
  if (!e) e = assert_situation(apriori.situation);
  return e;
}

bool Env::infer(const ClipsPrefilter::Options& options, std::string& error) {
  // Most epochs activate no rule (every reading as expected, the paper-table1 profile): then there is
  // nothing to run, and EnvRun's own bookkeeping (focus, garbage frame, periodic tasks) is skipped.
  long long fired = 0;
  if (GetNumberOfActivations(env_) > 0) {
    void* env = env_;
    const long long max = options.max_rule_firings;
    if (!guarded(*watch_, [&fired, env, max] { fired = EnvRun(env, max); })) {
      broken_ = abandoned_ = true;
      error = watch_->tripped();
      return false;
    }
  }
  if (!watch_->tripped().empty()) {
    broken_ = true;  // halted somewhere in the rules: rebuilt for the next epoch
    error = watch_->tripped();
    return false;
  }
  if (GetEvaluationError(env_) || GetHaltExecution(env_) || !captured_.empty()) {
    error = captured_.empty() ? "a rule raised an evaluation error" : trim(captured_);
    SetEvaluationError(env_, FALSE);
    SetHaltExecution(env_, FALSE);
    return false;
  }
  if (options.max_rule_firings > 0 && fired >= options.max_rule_firings) {
    error = "the rules fired " + std::to_string(fired) + " times on one epoch (a loop?)";
    return false;
  }
  return true;
}

bool Env::fold_verdict(struct fact* fact, AnswerFold& fold, PrefilterOutput& out, std::string& error) const {
  const std::string sensor = symbol_slot(fact, v_sensor_);
  const long long idx = integer_slot(fact, v_slot_, 0);
  bool ok = false;
  const Verdict v = parse_verdict(symbol_slot(fact, v_verdict_), ok);
  const std::string code = symbol_slot(fact, v_code_);
  const std::string rule = symbol_slot(fact, v_rule_);
  if (!ok) {
    error = "rule " + rule + " asserted a verdict that is not accept/downweight/reject";
    return false;
  }
  VerdictFold* acc = fold.of(sensor, idx);
  if (!acc) {
    error = "rule " + rule + " asserted a verdict on an unknown reading " + reading_name(sensor, idx);
    return false;
  }
  acc->add(v, number_slot(fact, v_sigma_, 0.0), symbol_slot(fact, v_escape_) == "yes");
  if (v != Verdict::accept || acc->escaped) add_flag(out.flags, code);
  out.reasons.push_back({code, rule, reading_name(sensor, idx), symbol_slot(fact, v_text_)});
  return true;
}

void Env::read_situation(struct fact* f, engine::Situation& s) const {
  const std::string c = symbol_slot(f, s_class_);
  if (c == "very_good")
    s.gnss_class = engine::GnssClass::very_good;
  else if (c == "good")
    s.gnss_class = engine::GnssClass::good;
  else if (c == "little")
    s.gnss_class = engine::GnssClass::little;
  else if (c == "none")
    s.gnss_class = engine::GnssClass::none;
  s.magnetic_disturbance = symbol_slot(f, s_magnetic_) == "yes";
  s.standstill = symbol_slot(f, s_standstill_) == "yes";
  const std::string g = symbol_slot(f, s_gait_);
  if (g == "standing")
    s.gait = engine::Gait::standing;
  else if (g == "walking")
    s.gait = engine::Gait::walking;
  else if (g == "running")
    s.gait = engine::Gait::running;
  if (s_vertical_ < 0) return;
  const std::string v = symbol_slot(f, s_vertical_);
  for (engine::Vertical e :
       {engine::Vertical::level, engine::Vertical::stairs, engine::Vertical::elevator, engine::Vertical::escalator})
    if (v == engine::to_string(e)) s.vertical = e;
}

bool Env::read_answer(const PrefilterInput& in, const engine::PrefilterFeatures& ft, PrefilterOutput& out,
                      std::string& error) {
  AnswerFold fold;
  struct fact* situation = nullptr;
  for (void* vf = EnvGetNextFact(env_, nullptr); vf; vf = EnvGetNextFact(env_, vf)) {
    auto* fact = static_cast<struct fact*>(vf);
    if (fact->factIndex <= baseline_index_) continue;
    void* t = fact->whichDeftemplate;
    if (t == verdict_.ptr) {
      if (!fold_verdict(fact, fold, out, error)) return false;
    } else if (t == flag_.ptr) {
      const std::string code = symbol_slot(fact, f_code_);
      add_flag(out.flags, code);
      out.reasons.push_back(
          {code, symbol_slot(fact, f_rule_), symbol_slot(fact, f_reading_), symbol_slot(fact, f_text_)});
    } else if (t == reason_.ptr) {
      out.reasons.push_back({symbol_slot(fact, r_code_), symbol_slot(fact, r_rule_), symbol_slot(fact, r_reading_),
                             symbol_slot(fact, r_text_)});
    } else if (t == situation_.ptr) {
      situation = fact;
    }
  }
  fold.apply(in, ft, out);
  if (situation) read_situation(situation, out.situation);
  return true;
}

bool Env::run(const PrefilterInput& in, PrefilterOutput& out, const ClipsPrefilter::Options& options,
              std::string& error) {
  captured_.clear();
  // out holds the a priori decisions until the answer is read back: the features take their sigmas.
  const engine::PrefilterFeatures features = engine::prefilter_features(in, out);

  // CLIPS cleans its garbage after every top-level assert; one cleanup for the whole epoch instead.
  // The lock stays until the epoch's facts are retracted (gc's destructor): the rules' own garbage
  // is collected by EnvRun in a frame of its own, and the one cleanup at the end frees the nodes of
  // this epoch's new values once (a cleanup before EnvRun would only unmark them, and their
  // retraction mark them again).
  sandbox::Watch watch(env_, options.epoch_deadline_s, options.memory_ceiling_bytes);
  watch_ = &watch;
  EnvIncrementGCLocks(env_);
  struct GcUnlock {
    Env* self;
    ~GcUnlock() {
      self->watch_ = nullptr;
      if (!self->broken_) EnvDecrementGCLocks(self->env_);  // a broken environment is not touched again
    }
  } gc{this};

  if (const char* e = assert_inputs(in, out, features, options)) {
    error = broken_ ? watch.tripped() : std::string(e);
    if (!broken_) clear_epoch_facts();
    return false;
  }
  const bool ok = infer(options, error) && read_answer(in, features, out, error);
  if (!broken_) clear_epoch_facts();
  return ok;
}

// ---- the shared pool ---------------------------------------------------------------------------

/// An environment of `rb` taken from its pool for one epoch (one built when none is idle), given
/// back at the end unless the sandbox's watch stopped it (broken: then it goes, and a later epoch
/// builds a new one).
class Lease {
 public:
  explicit Lease(const ClipsPrefilter::Impl& rb) : rb_(rb) {
    if (take_any() || make_new()) return;
    // The pool is full and every environment leased: wait for one to be given back.
    std::unique_lock lock(rb_.wait_mutex);
    ++rb_.waiting;
    for (;;) {
      const std::uint64_t seen = rb_.given_back_count;
      if (take_any()) break;
      if (rb_.alive.load() < rb_.max_environments) {  // one was dropped (stopped by the watch)
        lock.unlock();
        --rb_.waiting;
        if (make_new()) return;
        lock.lock();
        ++rb_.waiting;
        continue;
      }
      rb_.given_back.wait(lock, [&] { return rb_.given_back_count != seen; });
    }
    --rb_.waiting;
  }
  ~Lease() {
    if (!env_) return;
    if (env_->broken()) {
      env_.reset();
      --rb_.alive;
    } else {
      auto& own = rb_.shelf();
      std::lock_guard lock(own.mutex);
      own.idle.push_back(std::move(env_));
    }
    rb_.wake_one();
  }
  Lease(const Lease&) = delete;
  Lease& operator=(const Lease&) = delete;
  Env& operator*() const { return *env_; }
  Env* operator->() const { return env_.get(); }

 private:
  /// This CPU's shelf first (the environment given back last on this CPU), then the others'.
  bool take_any() {
    auto& own = rb_.shelf();
    if (take(own)) return true;
    for (auto& other : rb_.shelves)
      if (&other != &own && take(other)) return true;
    return false;
  }
  /// A new environment if the pool has room.
  bool make_new() {
    for (std::size_t n = rb_.alive.load(); n < rb_.max_environments;) {
      if (!rb_.alive.compare_exchange_weak(n, n + 1)) continue;
      std::vector<LoadError> errors;
      env_ = Env::create(rb_, errors);
      if (!env_) {
        // The same texts loaded once already; failing now means the process is out of memory.
        --rb_.alive;
        rb_.wake_one();
        throw RuleBaseError(errors);
      }
      ++rb_.environments;
      return true;
    }
    return false;
  }
  bool take(ClipsPrefilter::Impl::Shelf& shelf) {
    std::lock_guard lock(shelf.mutex);
    if (shelf.idle.empty()) return false;
    env_ = std::move(shelf.idle.back());
    shelf.idle.pop_back();
    return true;
  }
  const ClipsPrefilter::Impl& rb_;
  std::unique_ptr<Env> env_;
};

}  // namespace

// ---- ClipsPrefilter ---------------------------------------------------------------------------

ClipsPrefilter::ClipsPrefilter(const std::filesystem::path& dir) : ClipsPrefilter(dir, Options{}) {}

ClipsPrefilter::ClipsPrefilter(const std::filesystem::path& dir, Options options) : impl_(std::make_shared<Impl>()) {
  impl_->options = std::move(options);
  impl_->files = rule_files(dir);
  for (const auto& p : impl_->files) impl_->sources.emplace_back(p.string(), read_text(p));
  // The version depends on the files' names and texts, not on the directory they were read from.
  std::vector<std::pair<std::string, std::string>> named;
  for (const auto& [path, text] : impl_->sources)
    named.emplace_back(std::filesystem::path(path).filename().string(), text);
  impl_->version = fnv1a_hex(named);
  impl_->generation = g_next_generation.fetch_add(1);
  std::vector<LoadError> errors;
  std::unique_ptr<Env> env = Env::create(*impl_, errors);
  if (!env) throw RuleBaseError(errors);
  impl_->unfilled_input_slots = env->unfilled_input_slots();
  ++impl_->environments;
  ++impl_->alive;
  impl_->shelf().idle.push_back(std::move(env));  // the checked environment is the pool's first
}

ClipsPrefilter::~ClipsPrefilter() = default;

LoadResult ClipsPrefilter::load(const std::filesystem::path& dir, Options options) {
  LoadResult r;
  try {
    r.prefilter = std::make_shared<const ClipsPrefilter>(dir, std::move(options));
  } catch (const RuleBaseError& e) {
    r.errors = e.errors();
  }
  return r;
}

engine::PrefilterOutput ClipsPrefilter::assess(const engine::PrefilterInput& in) const {
  PrefilterOutput out = engine::default_decisions(in);
  const PrefilterOutput apriori = out;
  std::string error;
  const Lease env(*impl_);
  if (!env->run(in, out, impl_->options, error)) {
    ++impl_->runtime_errors;
    out = apriori;
    out.flags.push_back("RULE_ERROR");
    out.reasons.push_back({"RULE_ERROR", "clips-bridge", "epoch",
                           "The knowledge base failed on this epoch, so its readings were passed on "
                           "unchecked: " +
                               error});
  }
  return out;
}

const std::vector<std::string>& allowed_functions() { return sandbox::allowed_functions(); }

std::string ClipsPrefilter::name() const { return "clips " + impl_->version; }
const std::string& ClipsPrefilter::version() const { return impl_->version; }
std::uint64_t ClipsPrefilter::generation() const { return impl_->generation; }
const std::vector<std::filesystem::path>& ClipsPrefilter::files() const { return impl_->files; }
const std::vector<std::string>& ClipsPrefilter::unfilled_input_slots() const { return impl_->unfilled_input_slots; }
const std::vector<std::pair<std::string, std::string>>& ClipsPrefilter::sources() const { return impl_->sources; }
const ClipsPrefilter::Options& ClipsPrefilter::options() const { return impl_->options; }
std::uint64_t ClipsPrefilter::runtime_error_count() const { return impl_->runtime_errors.load(); }
std::uint64_t ClipsPrefilter::environments_created() const { return impl_->environments.load(); }
std::size_t ClipsPrefilter::hashed_facts() const { return Lease(*impl_)->hashed_facts(); }
std::uint64_t ClipsPrefilter::live_environments() { return g_live_environments.load(); }

}  // namespace wikaf::clips

// ---- the fact hash table: CLIPS's duplicate check, wrapped by the linker ------------------------
// (-Wl,--wrap=HandleFactDuplication etc., see engine/clips/CMakeLists.txt.) CLIPS keeps every fact
// in a hash table over all its fields for one purpose: refusing the assertion of a duplicate fact.
// Every environment here allows duplicates (EnvSetFactDuplication(TRUE) before any rule file; a rule
// base cannot change it: set-fact-duplication is not on the allow-list), and then CLIPS never
// searches that table, yet still hashes every field of a fact when it is asserted and again when it
// is retracted (a symbol field hashed character by character) and keeps an entry per fact. With
// duplicates allowed the three calls below do nothing; with them refused they are CLIPS's own. An
// environment of ours allows duplicates before it has any fact (Env::create), so none of its facts
// is ever in the table, and ClipsPrefilter::hashed_facts() (0) lets the tests check it.
extern "C" {
unsigned long __real_HandleFactDuplication(void* env, void* fact, intBool* duplicate);
void __real_AddHashedFact(void* env, struct fact* fact, unsigned long hash);
intBool __real_RemoveHashedFact(void* env, struct fact* fact);

unsigned long __wrap_HandleFactDuplication(void* env, void* fact, intBool* duplicate) {
  if (!EnvGetFactDuplication(env)) return __real_HandleFactDuplication(env, fact, duplicate);
  static_cast<struct fact*>(fact)->hashValue = 0;  // read only by that table's own code: not hashed
  *duplicate = FALSE;
  return 0;
}
void __wrap_AddHashedFact(void* env, struct fact* fact, unsigned long hash) {
  if (!EnvGetFactDuplication(env)) __real_AddHashedFact(env, fact, hash);
}
intBool __wrap_RemoveHashedFact(void* env, struct fact* fact) {
  if (!EnvGetFactDuplication(env)) return __real_RemoveHashedFact(env, fact);
  return TRUE;
}
}

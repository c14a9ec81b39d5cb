// The sandbox of the CLIPS environments (see clips_sandbox.hpp).
#include <time.h>

#include "engine/clips/clips_sandbox.hpp"

#include <algorithm>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <map>
#include <set>
#include <string>
#include <vector>

extern "C" {
#include <clips/clips.h>
}

namespace wikaf::clips::sandbox {

namespace {

thread_local Watch* t_watch = nullptr;

/// What the built-in rules call, and pure functions of the same kinds: control, logic,
/// comparison, predicates, arithmetic, strings and symbols without a router, multifields, and the
/// fact functions of the bridge's facts. Names in parentheses are CLIPS's own helpers of those.
// clang-format off
const std::vector<std::string> kAllowed = {
    // control and variables
    "if", "while", "loop-for-count", "(get-loop-count)", "progn", "progn$", "foreach", "(get-progn$-field)",
    "(get-progn$-index)", "switch", "break", "return", "bind", "(set-evaluation-error)", "(expansion-call)",
    "expand$",
    // logic and comparison
    "and", "or", "not", "eq", "neq", "=", "<>", "!=", ">", "<", ">=", "<=",
    // predicates
    "numberp", "floatp", "integerp", "lexemep", "stringp", "symbolp", "wordp", "multifieldp", "sequencep", "evenp",
    "oddp", "pointerp", "type",
    // arithmetic
    "+", "-", "*", "/", "div", "max", "min", "abs", "float", "integer", "mod", "round", "sqrt", "exp", "log", "log10",
    "**", "pi", "sin", "cos", "tan", "sec", "csc", "cot", "asin", "acos", "atan", "asec", "acsc", "acot", "sinh",
    "cosh", "tanh", "sech", "csch", "coth", "asinh", "acosh", "atanh", "asech", "acsch", "acoth", "deg-rad",
    "rad-deg", "deg-grad", "grad-deg",
    // strings and symbols (format writes to a router: the bridge's, which keeps errors only)
    "str-cat", "sym-cat", "str-index", "sub-string", "lowcase", "upcase", "str-compare", "str-length", "format",
    // multifields
    "create$", "nth$", "nth", "member$", "member", "subsetp", "delete$", "explode$", "implode$", "subseq$", "replace$",
    "insert$", "first$", "rest$", "length$", "length", "delete-member$", "replace-member$",
    // facts
    "assert", "retract", "modify", "duplicate", "fact-slot-value", "fact-slot-names", "fact-existp", "fact-index",
    "fact-relation", "find-fact", "find-all-facts", "do-for-fact", "do-for-all-facts", "delayed-do-for-all-facts",
    "any-factp", "(query-fact)", "(query-fact-slot)"};
// clang-format on

const std::vector<std::string>& sorted_allowed() {
  static const std::vector<std::string> sorted = [] {
    std::vector<std::string> v = kAllowed;
    std::sort(v.begin(), v.end());
    return v;
  }();
  return sorted;
}

bool allowed(const char* name) { return std::binary_search(sorted_allowed().begin(), sorted_allowed().end(), name); }

/// Halts the evaluation of `w`'s environment with `why`.
void trip(Watch& w, const std::string& why) {
  if (w.tripped_.empty()) w.tripped_ = why;
  SetEvaluationError(w.env_, TRUE);
  SetHaltExecution(w.env_, TRUE);
}

/// Every function outside the allow-list ends up here: an error naming it, nothing done.
void denied_function(void* env, DATA_OBJECT* result) {
  const char* name = "?";
  if (struct expr* e = EvaluationData(env)->CurrentExpression; e && e->type == FCALL)
    name = ValueToString(static_cast<struct FunctionDefinition*>(e->value)->callFunctionName);
  PrintErrorID(env, const_cast<char*>("WIKAF"), 1, FALSE);
  EnvPrintRouter(env, WERROR, "the function ");
  EnvPrintRouter(env, WERROR, name);
  EnvPrintRouter(env, WERROR, " is not allowed in a rule base\n");
  SetEvaluationError(env, TRUE);
  SetHaltExecution(env, TRUE);
  result->type = SYMBOL;
  result->value = EnvFalseSymbol(env);
}

/// The calling thread's CPU time, s (CLOCK_THREAD_CPUTIME_ID).
double thread_cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

/// The monotonic clock, s (CLOCK_MONOTONIC: read in user space, through the vDSO).
double monotonic_s() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

/// This thread's CPU time at `wall` (the monotonic clock, read just now) or a little more (never
/// less): the CPU clock read at most once a millisecond, plus the wall-clock time since, which the
/// thread cannot have outrun. An epoch
/// judged in microseconds then costs no system call for its watch's start.
constexpr double kCpuSampleMaxAge_s = 1e-3;
struct CpuSample {
  double wall_s = -1e300, cpu_s = 0.0;
};
thread_local CpuSample t_cpu_sample;
double thread_cpu_at_most_s_ahead(double wall) {
  if (wall - t_cpu_sample.wall_s > kCpuSampleMaxAge_s) {
    t_cpu_sample = {wall, thread_cpu_s()};
    return t_cpu_sample.cpu_s;
  }
  return t_cpu_sample.cpu_s + (wall - t_cpu_sample.wall_s);
}

/// True once the watch's thread has run for its deadline in CPU time. A thread's CPU time grows no
/// faster than the wall clock, so before the wall-clock deadline the CPU deadline cannot have
/// passed: the CPU clock, a system call (1.2 µs in this VM, where an epoch checks a few times),
/// is read only after the wall clock, which the vDSO reads in user space, says it could have.
bool past_deadline(const Watch& w) { return monotonic_s() > w.deadline_wall_s_ && thread_cpu_s() > w.deadline_cpu_s_; }

/// CLIPS calls this in its loops, between rule firings and at every deffunction call.
void periodic_check(void* env) {
  Watch* w = t_watch;
  if (!w || w->env_ != env || !w->tripped_.empty()) return;
  if (EvaluationData(env)->CurrentEvaluationDepth > kMaxCallDepth) {
    trip(*w, "the calls nested deeper than " + std::to_string(kMaxCallDepth));
  } else if (EnvMemUsed(env) > w->memory_soft_) {
    trip(*w, "the rules used more than " + std::to_string(w->memory_soft_ >> 20) + " MiB");
  } else if ((++w->calls_ & 15u) == 0 && past_deadline(*w)) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "the rules ran longer than %g s", w->deadline_s_);
    trip(*w, buf);
  }
}

// ---- the construct check ----------------------------------------------------------------------
// It walks the expressions CLIPS compiled (not the text): a call is an FCALL node (a function of
// the table) or a PCALL node (a deffunction), wherever it sits in the construct.

/// The functions (FCALL) and deffunctions (PCALL) an expression and its siblings call.
void collect_calls(void* env, const struct expr* e, std::set<std::string>& functions,
                   std::set<std::string>& deffunctions) {
  for (; e; e = e->nextArg) {
    if (e->type == FCALL)
      functions.insert(ValueToString(static_cast<const struct FunctionDefinition*>(e->value)->callFunctionName));
    else if (e->type == PCALL)
      deffunctions.insert(EnvGetDeffunctionName(env, e->value));
    else if (e->type == GCALL)
      functions.insert("a generic function");
    collect_calls(env, e->argList, functions, deffunctions);
  }
}

/// The functions outside the allow-list that `what` calls, as problems.
void check_calls(const std::string& what, const std::set<std::string>& functions, std::vector<std::string>& problems) {
  for (const std::string& name : functions)
    if (!allowed(name.c_str())) problems.push_back(what + " calls " + name + ", which is not allowed in a rule base");
}

void check_expression(void* env, const std::string& what, const struct expr* e, std::vector<std::string>& problems) {
  std::set<std::string> functions, deffunctions;
  collect_calls(env, e, functions, deffunctions);
  check_calls(what, functions, problems);
}

/// A cycle in the call graph of the deffunctions (empty if none): "f -> g -> f"; `longest_chain`
/// the most calls in a row otherwise.
std::string find_cycle(const std::map<std::string, std::set<std::string>>& calls, int& longest_chain) {
  std::map<std::string, int> state;  // 0 new, 1 on the path, 2 done
  std::map<std::string, int> depth;  // the longest chain of calls from a finished function
  std::vector<std::string> path;
  std::string cycle;
  auto visit = [&](auto&& self, const std::string& f) -> void {
    state[f] = 1;
    path.push_back(f);
    int deepest = 0;
    for (const std::string& g : calls.at(f)) {
      if (!cycle.empty()) break;
      if (state[g] == 1) {
        for (auto it = std::find(path.begin(), path.end(), g); it != path.end(); ++it) cycle += *it + " -> ";
        cycle += g;
      } else if (state[g] == 0) {
        self(self, g);
      }
      deepest = std::max(deepest, depth[g] + 1);
    }
    depth[f] = deepest;
    longest_chain = std::max(longest_chain, deepest);
    path.pop_back();
    state[f] = 2;
  };
  for (const auto& [f, callees] : calls) {
    if (state[f] == 0 && cycle.empty()) visit(visit, f);
  }
  return cycle;
}

void check_deffunctions(void* env, std::vector<std::string>& problems) {
  std::map<std::string, std::set<std::string>> calls;
  for (void* d = EnvGetNextDeffunction(env, nullptr); d; d = EnvGetNextDeffunction(env, d)) {
    const std::string name = EnvGetDeffunctionName(env, d);
    std::set<std::string> functions;
    collect_calls(env, static_cast<DEFFUNCTION*>(d)->code, functions, calls[name]);
    check_calls("deffunction " + name, functions, problems);
  }
  for (auto& [name, callees] : calls)
    for (const std::string& g : callees) calls[g];  // every callee is a node
  int longest = 0;
  const std::string cycle = find_cycle(calls, longest);
  if (!cycle.empty()) {
    problems.push_back("the deffunctions call themselves (" + cycle + "): recursion is not allowed in a rule base");
  } else if (longest >= kMaxCallDepth / 2) {
    problems.push_back("a chain of " + std::to_string(longest + 1) +
                       " deffunctions calling each other is longer than " + std::to_string(kMaxCallDepth / 2) +
                       ", the most a rule base may nest");
  }
}

}  // namespace

const std::vector<std::string>& allowed_functions() { return sorted_allowed(); }

void restrict_environment(void* env) {
  // CLIPS's own definstances (initial-object) would need make-instance and delete-instance at
  // every reset: it goes, and one reset now (while they are still allowed) deletes its instance.
  // A rule base has no object patterns that could wait for it.
  if (void* d = EnvFindDefinstances(env, "initial-object")) EnvUndefinstances(env, d);
  EnvReset(env);
  for (struct FunctionDefinition* f = GetFunctionList(env); f; f = f->next) {
    if (allowed(ValueToString(f->callFunctionName))) continue;
    f->functionPointer = reinterpret_cast<int (*)(void)>(reinterpret_cast<void (*)(void)>(&denied_function));
    f->returnValueType = 'u';
    f->environmentAware = TRUE;
    f->parser = nullptr;
    f->context = nullptr;
  }
  EnvAddPeriodicFunction(env, "wikaf-watch", periodic_check, 0);
}

void forget_abandoned_frames(void* env) {
  UtilityData(env)->CurrentGarbageFrame = &UtilityData(env)->MasterGarbageFrame;
  UtilityData(env)->GarbageCollectionLocks = 0;
  EvaluationData(env)->CurrentEvaluationDepth = 0;
}

std::vector<std::string> check_constructs(void* env) {
  std::vector<std::string> problems;
  if (EnvGetNextDefgeneric(env, nullptr)) problems.push_back("defgeneric and defmethod are not allowed in a rule base");
  if (EnvGetNextDefinstances(env, nullptr)) problems.push_back("definstances are not allowed in a rule base");
  void* main_module = EnvGetNextDefmodule(env, nullptr);
  if (main_module && EnvGetNextDefmodule(env, main_module))
    problems.push_back("defmodule is not allowed in a rule base");
  for (void* c = EnvGetNextDefclass(env, nullptr); c; c = EnvGetNextDefclass(env, c)) {
    const auto* cls = static_cast<DEFCLASS*>(c);
    if (!cls->system)
      problems.push_back(std::string("defclass ") + EnvGetDefclassName(env, c) + " is not allowed in a rule base");
    for (short i = 0; i < cls->handlerCount; ++i)
      if (!cls->handlers[i].system)
        problems.push_back(std::string("defmessage-handler ") + EnvGetDefclassName(env, c) + " " +
                           ValueToString(cls->handlers[i].name) + " is not allowed in a rule base");
  }
  for (void* r = EnvGetNextDefrule(env, nullptr); r; r = EnvGetNextDefrule(env, r))
    for (auto* d = static_cast<struct defrule*>(r); d; d = d->disjunct)
      check_expression(env, std::string("defrule ") + EnvGetDefruleName(env, r), d->actions, problems);
  for (void* t = EnvGetNextDeftemplate(env, nullptr); t; t = EnvGetNextDeftemplate(env, t))
    for (auto* slot = static_cast<struct deftemplate*>(t)->slotList; slot; slot = slot->next)
      check_expression(env, std::string("deftemplate ") + EnvGetDeftemplateName(env, t), slot->defaultList, problems);
  for (void* d = EnvGetNextDeffacts(env, nullptr); d; d = EnvGetNextDeffacts(env, d))
    check_expression(env, std::string("deffacts ") + EnvGetDeffactsName(env, d),
                     static_cast<struct deffacts*>(d)->assertList, problems);
  for (void* g = EnvGetNextDefglobal(env, nullptr); g; g = EnvGetNextDefglobal(env, g))
    check_expression(env, std::string("defglobal ?*") + EnvGetDefglobalName(env, g) + "*",
                     static_cast<struct defglobal*>(g)->initial, problems);
  check_deffunctions(env, problems);
  return problems;
}

Watch::Watch(void* env, double deadline_s, std::size_t memory_bytes)
    : env_(env),
      deadline_wall_s_(monotonic_s() + deadline_s),
      deadline_cpu_s_(thread_cpu_at_most_s_ahead(deadline_wall_s_ - deadline_s) + deadline_s),
      deadline_s_(deadline_s),
      memory_soft_(static_cast<long>(memory_bytes)),
      memory_hard_(2 * static_cast<long>(memory_bytes)),
      previous_(t_watch) {
  t_watch = this;
}

Watch::~Watch() { t_watch = previous_; }

}  // namespace wikaf::clips::sandbox

// ---- the hard memory ceiling: CLIPS's allocators, wrapped by the linker ------------------------
// (-Wl,--wrap=genalloc etc., see engine/clips/CMakeLists.txt.) A request that takes the watched
// environment over its hard ceiling is not made: the evaluation is abandoned through the watch's
// jump (CLIPS would crash on a null pointer), or, with no jump armed, noted and allowed.

namespace {
bool over_ceiling(void* env, std::size_t size) {
  wikaf::clips::sandbox::Watch* w = wikaf::clips::sandbox::t_watch;
  if (!w || w->env_ != env || w->abandoned_) return false;
  if (EnvMemUsed(env) + static_cast<long>(size) <= w->memory_hard_) return false;
  if (w->tripped_.empty())
    w->tripped_ = "the rules asked for more than " + std::to_string(w->memory_hard_ >> 20) + " MiB";
  if (!w->jump) return false;
  w->abandoned_ = true;
  std::longjmp(*w->jump, 1);
}
}  // namespace

extern "C" {
void* __real_genalloc(void*, size_t);
void* __real_genrealloc(void*, void*, size_t, size_t);
void* __real_gm1(void*, size_t);
void* __real_gm2(void*, size_t);
void* __real_gm3(void*, size_t);

void* __wrap_genalloc(void* env, size_t size) {
  over_ceiling(env, size);
  return __real_genalloc(env, size);
}
void* __wrap_genrealloc(void* env, void* old, size_t old_size, size_t new_size) {
  if (new_size > old_size) over_ceiling(env, new_size - old_size);
  return __real_genrealloc(env, old, old_size, new_size);
}
void* __wrap_gm1(void* env, size_t size) {
  over_ceiling(env, size);
  return __real_gm1(env, size);
}
void* __wrap_gm2(void* env, size_t size) {
  over_ceiling(env, size);
  return __real_gm2(env, size);
}
void* __wrap_gm3(void* env, size_t size) {
  over_ceiling(env, size);
  return __real_gm3(env, size);
}
}

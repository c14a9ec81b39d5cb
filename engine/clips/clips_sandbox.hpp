#pragma once
// The sandbox of every CLIPS environment the bridge builds (internal to engine/clips; the only
// other file that includes clips.h is clips_sandbox.cpp):
//  - the allow-list: every CLIPS function outside it is redefined, before any rule file is
//    loaded, to raise an evaluation error naming itself (calls, defglobal initialisers, dynamic
//    defaults and rule conditions all go through that one function table);
//  - the static check after loading: no construct outside defrule, deftemplate, deffacts,
//    deffunction and defglobal, no call of a function outside the allow-list in any construct,
//    and no cycle (recursion) in the call graph of the deffunctions;
//  - the watch while CLIPS evaluates: a deadline (steady clock), a memory ceiling of the
//    environment and a call-depth limit, checked by a CLIPS periodic function; and a hard memory
//    ceiling checked before each of CLIPS's allocations (the linker wraps genalloc & co.), which
//    abandons the evaluation (longjmp) rather than let one allocation take the process.
#include <chrono>
#include <csetjmp>
#include <cstddef>
#include <string>
#include <vector>

namespace wikaf::clips::sandbox {

/// The CLIPS functions a rule base may call, sorted (docs/knowledge-base.md lists them).
const std::vector<std::string>& allowed_functions();

/// Redefines every function of `env` outside allowed_functions() to raise an error and installs
/// the watch's periodic function. Call right after CreateEnvironment, before loading anything.
void restrict_environment(void* env);

/// After a jump out of CLIPS (Watch::abandoned): CLIPS keeps its garbage frames on the C stack of
/// the calls the jump left, so the environment points back to the outermost frame (what the left
/// frames held is not freed) before DestroyEnvironment may run. The environment is not used again.
void forget_abandoned_frames(void* env);

/// The static check of a loaded environment: the problems found, one sentence each (empty: none).
std::vector<std::string> check_constructs(void* env);

/// The deepest chain of nested deffunction (and rule) calls the watch allows.
constexpr int kMaxCallDepth = 128;

/// The limits of one evaluation of an environment, armed on this thread while it lasts.
class Watch {
 public:
  /// `deadline_s` seconds of this thread's CPU time from now (not wall time: a thread that waits
  /// for a core on a loaded machine does not run out of time, so the same rules on the same epoch
  /// give the same verdict however busy the machine is, and a replay agrees with the live run;
  /// never less CPU time than that, at most 1 ms more, since the start is read from a sample of
  /// the CPU clock at most 1 ms old);
  /// `memory_bytes` of CLIPS memory in the environment (EnvMemUsed) halts the evaluation at the
  /// next periodic check; twice that is refused at the allocation.
  Watch(void* env, double deadline_s, std::size_t memory_bytes);
  ~Watch();
  Watch(const Watch&) = delete;
  Watch& operator=(const Watch&) = delete;

  /// Set by the caller between setjmp and the CLIPS call: the point an allocation over the hard
  /// ceiling jumps back to. Null: the allocation is only noted (tripped) and allowed.
  std::jmp_buf* jump = nullptr;
  /// Why the evaluation was stopped ("" if it was not): the deadline, the memory or the depth.
  const std::string& tripped() const { return tripped_; }
  /// True when an allocation was abandoned by the jump: the environment is inconsistent and must
  /// not be used again.
  bool abandoned() const { return abandoned_; }

  // internal, for the callbacks in clips_sandbox.cpp
  void* env_;
  /// The monotonic clock when the CPU deadline could be reached first, s (declared first: the CPU
  /// deadline's start is taken at the same reading of that clock).
  double deadline_wall_s_;
  double deadline_cpu_s_;  ///< this thread's CPU time when the watch runs out, s
  double deadline_s_;
  long memory_soft_, memory_hard_;
  unsigned calls_ = 0;
  std::string tripped_;
  bool abandoned_ = false;
  Watch* previous_ = nullptr;
};

}  // namespace wikaf::clips::sandbox

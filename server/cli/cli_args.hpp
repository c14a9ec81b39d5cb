#pragma once
// Minimal option parsing for the subcommands: --name value, --flag, positional arguments.
#include <cstdlib>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace wikaf::app {

class Args {
 public:
  /// value_options take a value (--seeds 20 or --seeds=20); flag_options take none.
  Args(int argc, char** argv, std::set<std::string> value_options, std::set<std::string> flag_options) {
    for (int i = 1; i < argc; ++i) {
      std::string a = argv[i];
      if (a.rfind("--", 0) != 0 || a == "--") {
        positional_.push_back(a);
        continue;
      }
      std::string name = a.substr(2), value;
      const auto eq = name.find('=');
      bool has_value = eq != std::string::npos;
      if (has_value) value = name.substr(eq + 1), name = name.substr(0, eq);
      if (flag_options.count(name) && !has_value) {
        flags_.insert(name);
      } else if (value_options.count(name)) {
        if (!has_value) {
          if (i + 1 >= argc) {
            error_ = "--" + name + " needs a value";
            return;
          }
          value = argv[++i];
        }
        values_.emplace_back(name, value);
      } else {
        error_ = "unknown option --" + name;
        return;
      }
    }
  }
  const std::optional<std::string>& error() const { return error_; }
  bool flag(const std::string& name) const { return flags_.count(name) > 0; }
  std::optional<std::string> value(const std::string& name) const {
    for (auto it = values_.rbegin(); it != values_.rend(); ++it)
      if (it->first == name) return it->second;
    return std::nullopt;
  }
  std::string value_or(const std::string& name, const std::string& fallback) const {
    auto v = value(name);
    return v ? *v : fallback;
  }
  /// Parses an integer option; returns false (and sets error) if it is not one.
  bool integer(const std::string& name, long long& out) {
    auto v = value(name);
    if (!v) return true;
    char* end = nullptr;
    out = std::strtoll(v->c_str(), &end, 10);
    if (v->empty() || *end) {
      error_ = "--" + name + " must be an integer";
      return false;
    }
    return true;
  }
  const std::vector<std::string>& positional() const { return positional_; }

 private:
  std::vector<std::pair<std::string, std::string>> values_;
  std::set<std::string> flags_;
  std::vector<std::string> positional_;
  std::optional<std::string> error_;
};

}  // namespace wikaf::app

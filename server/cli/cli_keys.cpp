// wikaf keys: API keys in the service's database (create, list, revoke).
#include <cstdio>
#include <cstdlib>
#include <ctime>

#include "server/cli/cli_args.hpp"
#include "server/app/keys.hpp"
#include "server/app/session_manager.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

static const char* kKeysHelp =
    "usage: wikaf keys create --role device|operator|admin --user NAME [--label TEXT] [--db FILE]\n"
    "       wikaf keys list [--db FILE]\n"
    "       wikaf keys revoke KEY_ID [--db FILE]\n"
    "Manages the API keys in the database (default wikaf.db or $WIKAF_DB). A new key is printed once;\n"
    "only its SHA-256 is stored.\n";

int cmd_keys(int argc, char** argv) {
  Args args(argc, argv, {"role", "user", "label", "db"}, {"help"});
  if (args.flag("help")) {
    std::fputs(kKeysHelp, stdout);
    return 0;
  }
  const auto& pos = args.positional();
  if (args.error() || pos.empty()) {
    std::fprintf(stderr, "wikaf keys: %s\n%s", args.error() ? args.error()->c_str() : "which action?", kKeysHelp);
    return 2;
  }
  std::string db = "wikaf.db";
  if (const char* env = std::getenv("WIKAF_DB"); env && *env) db = env;
  db = args.value_or("db", db);
  std::string error;
  auto storage = Storage::open({db, true, 16}, error);
  if (!storage) {
    std::fprintf(stderr, "wikaf keys: %s\n", error.c_str());
    return 1;
  }
  const std::string& action = pos[0];
  if (action == "create") {
    const std::string role = args.value_or("role", ""), user = args.value_or("user", "");
    if ((role != "device" && role != "operator" && role != "admin") || user.empty()) {
      std::fprintf(stderr, "wikaf keys create: --role device|operator|admin and --user NAME are required\n");
      return 2;
    }
    NewKey k = make_key(role, user, args.value_or("label", ""));
    WriteBatch b;
    b.insert_keys.push_back(k.record);
    if (std::string e = storage->write(std::move(b)); !e.empty()) {
      std::fprintf(stderr, "wikaf keys: %s\n", e.c_str());
      return 1;
    }
    std::printf("id %s role %s user %s\nkey %s\n(the key is shown once; only its hash is stored)\n",
                k.record.id.c_str(), role.c_str(), user.c_str(), k.secret.c_str());
    return 0;
  }
  if (action == "list") {
    std::printf("%-22s %-9s %-20s %-8s %s\n", "id", "role", "user", "state", "label");
    for (const KeyRecord& k : storage->keys())
      std::printf("%-22s %-9s %-20s %-8s %s\n", k.id.c_str(), k.role.c_str(), k.user.c_str(),
                  k.revoked_unix_s ? "revoked" : "active", k.label.c_str());
    return 0;
  }
  if (action == "revoke") {
    if (pos.size() != 2) {
      std::fprintf(stderr, "wikaf keys revoke: which key id?\n");
      return 2;
    }
    bool found = false;
    for (const KeyRecord& k : storage->keys()) found = found || (k.id == pos[1] && !k.revoked_unix_s);
    if (!found) {
      std::fprintf(stderr, "wikaf keys revoke: no active key %s\n", pos[1].c_str());
      return 1;
    }
    WriteBatch b;
    b.revoke_keys.push_back({pos[1], unix_now_s()});
    if (std::string e = storage->write(std::move(b)); !e.empty()) {
      std::fprintf(stderr, "wikaf keys: %s\n", e.c_str());
      return 1;
    }
    std::printf("revoked %s\n", pos[1].c_str());
    return 0;
  }
  std::fprintf(stderr, "wikaf keys: unknown action '%s'\n%s", action.c_str(), kKeysHelp);
  return 2;
}

}  // namespace wikaf::app

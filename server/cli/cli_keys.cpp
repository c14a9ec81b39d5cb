// wikaf keys: API keys in the service's database (create, list, revoke).
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <system_error>

#include "server/cli/cli_parse.hpp"
#include "server/app/keys.hpp"
#include "server/app/session_manager.hpp"
#include "server/codec/api_json.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

int cmd_keys(int argc, char** argv) {
  CLI::App app{"Manages the API keys in the database. A new key is printed once; only its SHA-256 is stored.",
               "wikaf keys"};
  configure_parser(app);
  app.require_subcommand(1);
  std::string db = "wikaf.db", role, user, label, key_id, org = "default";
  bool create_database = false;
  CLI::App* create = app.add_subcommand("create", "create a key and print it once");
  CLI::App* list = app.add_subcommand("list", "list the keys (never the keys themselves)");
  CLI::App* revoke = app.add_subcommand("revoke", "revoke a key by its id");
  app.add_option("--db", db, "the database file, or a PostgreSQL URL")->envname("WIKAF_DB");
  for (CLI::App* sub : {create, list, revoke}) {
    configure_parser(*sub);
    sub->add_option("--db", db, "the database file, or a PostgreSQL URL")->envname("WIKAF_DB");
  }
  create->add_option("--role", role, "device, operator or admin")
      ->required()
      ->check(CLI::IsMember({"device", "operator", "admin"}));
  create->add_option("--user", user, "the user the key belongs to")->required()->check([](const std::string& v) {
    return v.empty() ? std::string("must not be empty") : std::string();
  });
  create->add_option("--label", label, "a note shown in the list");
  create->add_option("--org", org, "the organisation the key belongs to (an operator sees only its sessions)")
      ->default_str("default")
      ->check([](const std::string& v) {
        return valid_org_name(v) ? std::string() : std::string("must be 1..64 of A-Z a-z 0-9 . _ -");
      });
  create->add_flag("--create", create_database,
                   "start a new database if there is none at --db (else that is an error)");
  revoke->add_option("KEY_ID", key_id, "the key's id, as 'wikaf keys list' shows it")->required();
  if (const auto status = parse_arguments(app, argc, argv)) return *status;
  // A key is for the service that runs on this database: in another directory, a key written to a
  // new, empty database would be printed and then refused by the service.
  std::error_code exists_error;
  // (A PostgreSQL database is made by its administrator: opening one that is not there fails.)
  if (!is_postgresql_url(db) && !std::filesystem::exists(db, exists_error) && !(create->parsed() && create_database)) {
    std::fprintf(stderr,
                 "wikaf keys: there is no database %s (the service's is wikaf.db where it runs, or $WIKAF_DB; name it "
                 "with --db)%s\n",
                 db.c_str(), create->parsed() ? "; give --create to start a new one" : "");
    return 1;
  }
  std::string error;
  auto storage = Storage::open({db, true, 16}, error);
  if (!storage) {
    std::fprintf(stderr, "wikaf keys: %s\n", error.c_str());
    return 1;
  }
  if (create->parsed()) {
    NewKey k = make_key(role, user, label, org);
    WriteBatch b;
    b.insert_keys.push_back(k.record);
    if (std::string e = storage->write(std::move(b)); !e.empty()) {
      std::fprintf(stderr, "wikaf keys: %s\n", e.c_str());
      return 1;
    }
    std::printf("id %s role %s user %s org %s\nkey %s\n(the key is shown once; only its hash is stored)\n",
                k.record.id.c_str(), role.c_str(), user.c_str(), org.c_str(), k.secret.c_str());
    return 0;
  }
  if (list->parsed()) {
    std::printf("%-22s %-9s %-20s %-16s %-8s %s\n", "id", "role", "user", "org", "state", "label");
    for (const KeyRecord& k : storage->keys())
      std::printf("%-22s %-9s %-20s %-16s %-8s %s\n", k.id.c_str(), k.role.c_str(), k.user.c_str(), k.org.c_str(),
                  k.revoked_unix_s ? "revoked" : "active", k.label.c_str());
    return 0;
  }
  {  // revoke
    bool found = false;
    for (const KeyRecord& k : storage->keys()) found = found || (k.id == key_id && !k.revoked_unix_s);
    if (!found) {
      std::fprintf(stderr, "wikaf keys revoke: no active key %s\n", key_id.c_str());
      return 1;
    }
    WriteBatch b;
    b.revoke_keys.push_back({key_id, unix_now_s()});
    if (std::string e = storage->write(std::move(b)); !e.empty()) {
      std::fprintf(stderr, "wikaf keys: %s\n", e.c_str());
      return 1;
    }
    std::printf("revoked %s\n", key_id.c_str());
    return 0;
  }
}

}  // namespace wikaf::app

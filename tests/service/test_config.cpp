// Configuration of `wikaf serve`: file, environment, flags; secrets masked when printed.
#include <gtest/gtest.h>

#include <cstdlib>

#include "server/codec/api_json.hpp"
#include "server/config/service_config.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

TEST(ServiceConfig, FileThenEnvironmentThenSettings) {
  ServiceConfig c;
  EXPECT_EQ(c.listen_host, "127.0.0.1");
  EXPECT_EQ(c.listen_port, 8080);
  EXPECT_EQ(c.db_path, "wikaf.db");
  std::string error;
  ASSERT_TRUE(apply_config_file(c, R"({"listen": "0.0.0.0:9000", "ws_port": "off", "db": "/tmp/x.db",
                                      "http_threads": 3, "request_deadline_s": 2.5, "admin_key": "wk_secret_secret_secret"})",
                                error))
      << error;
  EXPECT_EQ(c.listen_host, "0.0.0.0");
  EXPECT_EQ(c.listen_port, 9000);
  EXPECT_FALSE(c.ws_enabled);
  EXPECT_EQ(c.http_threads, 3);
  EXPECT_DOUBLE_EQ(c.head_timeout_s, 2.5);  // request_deadline_s: the deprecated alias
  ::setenv("WIKAF_DB", "/tmp/env.db", 1);
  ::setenv("WIKAF_LISTEN", ":0", 1);
  ASSERT_TRUE(apply_environment(c, error)) << error;
  ::unsetenv("WIKAF_DB");
  ::unsetenv("WIKAF_LISTEN");
  EXPECT_EQ(c.db_path, "/tmp/env.db");
  EXPECT_EQ(c.listen_host, "0.0.0.0");
  EXPECT_EQ(c.listen_port, 0);
  ASSERT_TRUE(apply_setting(c, "ws_port", "0", error));
  EXPECT_TRUE(c.ws_enabled);
  const std::string printed = encode_config_masked(c);
  EXPECT_EQ(printed.find("wk_secret"), std::string::npos) << printed;
  EXPECT_NE(printed.find("\"admin_key\":\"***\""), std::string::npos) << printed;
  EXPECT_FALSE(apply_setting(c, "listen", "host:99999", error));
  EXPECT_FALSE(apply_setting(c, "http_threads", "zero", error));
  EXPECT_FALSE(apply_setting(c, "colour", "red", error));
  EXPECT_NE(error.find("colour"), std::string::npos);
  EXPECT_EQ(c.retention_days, 0.0);  // off unless set
  ASSERT_TRUE(apply_config_file(c, R"({"retention_days": 30})", error)) << error;
  EXPECT_EQ(c.retention_days, 30.0);
  ::setenv("WIKAF_RETENTION_DAYS", "7.5", 1);
  ASSERT_TRUE(apply_environment(c, error)) << error;
  ::unsetenv("WIKAF_RETENTION_DAYS");
  EXPECT_EQ(c.retention_days, 7.5);
  EXPECT_NE(encode_config_masked(c).find("\"retention_days\":7.5"), std::string::npos);
  EXPECT_FALSE(apply_setting(c, "retention_days", "-1", error));
  EXPECT_FALSE(apply_setting(c, "retention_days", "a week", error));
  EXPECT_EQ(c.node_id, "");  // a single node unless set
  ::setenv("WIKAF_NODE_ID", "node-2.eu_1", 1);
  ASSERT_TRUE(apply_environment(c, error)) << error;
  ::unsetenv("WIKAF_NODE_ID");
  EXPECT_EQ(c.node_id, "node-2.eu_1");
  EXPECT_NE(encode_config_masked(c).find("\"node_id\":\"node-2.eu_1\""), std::string::npos);
  EXPECT_FALSE(apply_setting(c, "node_id", "a\r\nSet-Cookie: x", error));  // it goes into a header
  EXPECT_FALSE(apply_setting(c, "node_id", "node 1", error));
  EXPECT_FALSE(apply_setting(c, "node_id", std::string(65, 'n'), error));
  EXPECT_EQ(c.node_id, "node-2.eu_1");
  EXPECT_FALSE(apply_config_file(c, "[1,2]", error));
  EXPECT_FALSE(apply_config_file(c, R"({"max_batch_epochs": {"a": 1}})", error));
}

TEST(ServiceConfig, CheckpointSettings) {
  ServiceConfig c;
  std::string error;
  EXPECT_EQ(c.checkpoint_every_epochs, 100);
  EXPECT_EQ(c.checkpoint_interval_s, 60.0);
  ASSERT_TRUE(apply_config_file(c, R"({"checkpoint_every_epochs": 50, "checkpoint_interval_s": 0})", error)) << error;
  EXPECT_EQ(c.checkpoint_every_epochs, 50);
  EXPECT_EQ(c.checkpoint_interval_s, 0.0);
  ::setenv("WIKAF_CHECKPOINT_INTERVAL_S", "12.5", 1);
  ASSERT_TRUE(apply_environment(c, error)) << error;
  ::unsetenv("WIKAF_CHECKPOINT_INTERVAL_S");
  EXPECT_EQ(c.checkpoint_interval_s, 12.5);
  const std::string printed = encode_config_masked(c);
  EXPECT_NE(printed.find("\"checkpoint_every_epochs\":50"), std::string::npos) << printed;
  EXPECT_NE(printed.find("\"checkpoint_interval_s\":12.5"), std::string::npos) << printed;
  EXPECT_FALSE(apply_setting(c, "checkpoint_every_epochs", "-1", error));
  EXPECT_FALSE(apply_setting(c, "checkpoint_every_epochs", "1.5", error));
  EXPECT_FALSE(apply_setting(c, "checkpoint_interval_s", "-0.1", error));
  EXPECT_FALSE(apply_setting(c, "checkpoint_interval_s", "soon", error));
}

TEST(KeysCommand, CreateListRevoke) {
  TempDir dir;
  const std::string db = dir.file("keys.db");
  auto run = [&](const std::string& args, std::string& out) {
    FILE* p = popen((std::string(WIKAF_BINARY) + " keys " + args + " --db " + db + " 2>&1").c_str(), "r");
    char buf[512];
    out.clear();
    while (p && fgets(buf, sizeof buf, p)) out += buf;
    return p ? pclose(p) : -1;
  };
  std::string out;
  ASSERT_EQ(run("create --create --role device --user alice --label phone", out), 0) << out;
  const auto at = out.find("id ");
  ASSERT_NE(at, std::string::npos) << out;
  const std::string id = out.substr(at + 3, out.find(' ', at + 3) - at - 3);
  const auto key_at = out.find("key wk_") + 4;
  const std::string key = out.substr(key_at, out.find_first_of(" \n", key_at) - key_at);
  ASSERT_EQ(key.size(), 80u) << out;
  ASSERT_EQ(run("list", out), 0);
  EXPECT_NE(out.find(id), std::string::npos);
  EXPECT_NE(out.find("active"), std::string::npos);
  EXPECT_EQ(out.find(key), std::string::npos) << "list never shows keys";
  ASSERT_EQ(run("revoke " + id, out), 0) << out;
  ASSERT_EQ(run("list", out), 0);
  EXPECT_NE(out.find("revoked"), std::string::npos);
  EXPECT_NE(run("revoke " + id, out), 0);
  EXPECT_NE(run("create --role king --user x", out), 0);
  // Organisations: a key is the default organisation's unless --org names one.
  ASSERT_EQ(run("create --role operator --user olga --org north-1", out), 0) << out;
  EXPECT_NE(out.find("org north-1"), std::string::npos) << out;
  ASSERT_EQ(run("list", out), 0);
  EXPECT_NE(out.find("north-1"), std::string::npos) << out;
  EXPECT_NE(out.find("default"), std::string::npos) << out;
  EXPECT_NE(run("create --role operator --user olga --org 'two words'", out), 0) << out;
  EXPECT_NE(out.find("--org"), std::string::npos) << out;
}

}  // namespace
TEST(ServiceConfig, ADatabaseUrlsPasswordIsMaskedInThePrintout) {
  ServiceConfig c;
  std::string error;
  ::setenv("WIKAF_DB", "postgresql://wikaf:s3cr3t@db.internal:5432/wikaf", 1);
  ASSERT_TRUE(apply_environment(c, error)) << error;
  ::unsetenv("WIKAF_DB");
  EXPECT_EQ(c.db_path, "postgresql://wikaf:s3cr3t@db.internal:5432/wikaf");  // selects PostgreSQL as it is
  const std::string printed = encode_config_masked(c);
  EXPECT_EQ(printed.find("s3cr3t"), std::string::npos) << printed;
  EXPECT_NE(printed.find("postgresql://wikaf:***@db.internal:5432/wikaf"), std::string::npos) << printed;
  EXPECT_EQ(setting_text(c, "db").find("s3cr3t"), std::string::npos);
  EXPECT_EQ(mask_database_password("postgres://u:s@c:r@et@h/db?sslmode=require"),
            "postgres://u:***@h/db?sslmode=require");
  EXPECT_EQ(mask_database_password("postgresql://u@h/db?sslmode=require&password=secret"),
            "postgresql://u@h/db?sslmode=require&password=***");
  EXPECT_EQ(mask_database_password("postgresql://h/db"), "postgresql://h/db");
  EXPECT_EQ(mask_database_password("/tmp/a:b@c.db"), "/tmp/a:b@c.db");  // a SQLite file as it is
}

}  // namespace wikaf::app

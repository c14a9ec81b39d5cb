-- 0001: sessions, their epochs (raw JSON as received and the estimate JSON), API keys.
-- Times *_unix_s are wall-clock seconds since 1970 (server clock); t_s is the epoch's own time.
CREATE TABLE sessions (
  id               TEXT PRIMARY KEY,
  user_name        TEXT NOT NULL,
  key_id           TEXT NOT NULL,
  device_profile   TEXT NOT NULL,
  motion_model     TEXT NOT NULL,
  setup_json       TEXT NOT NULL,          -- origin, anchor, time base as given at open
  state            TEXT NOT NULL CHECK (state IN ('open', 'closed')),
  close_reason     TEXT,
  created_unix_s   REAL NOT NULL,
  updated_unix_s   REAL NOT NULL,
  closed_unix_s    REAL,
  epochs           INTEGER NOT NULL DEFAULT 0,
  last_seq         INTEGER NOT NULL DEFAULT -1,
  last_t_s         REAL
);
CREATE INDEX sessions_by_state ON sessions (state);
CREATE INDEX sessions_by_user ON sessions (user_name);

CREATE TABLE epochs (
  session_id       TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  n                INTEGER NOT NULL,       -- 1, 2, ... in processing order (the replay order)
  seq              INTEGER,                -- client sequence number (NULL if not given)
  t_s              REAL NOT NULL,
  raw_json         TEXT NOT NULL,          -- the epoch as received
  estimate_json    TEXT NOT NULL,          -- the estimate with its explanation
  received_unix_s  REAL NOT NULL,
  PRIMARY KEY (session_id, n)
) WITHOUT ROWID;
CREATE UNIQUE INDEX epochs_by_seq ON epochs (session_id, seq) WHERE seq IS NOT NULL;
CREATE INDEX epochs_by_time ON epochs (session_id, t_s);

CREATE TABLE api_keys (
  id               TEXT PRIMARY KEY,
  hash_hex         TEXT NOT NULL UNIQUE,   -- SHA-256 of the key; the key itself is never stored
  role             TEXT NOT NULL CHECK (role IN ('device', 'operator', 'admin')),
  user_name        TEXT NOT NULL,
  label            TEXT NOT NULL DEFAULT '',
  created_unix_s   REAL NOT NULL,
  revoked_unix_s   REAL
);

-- 0008: checkpoints (issue 19): a session's filter state after its epoch after_n, one per session
-- (the latest), with the engine's session-state format version. PostgreSQL dialect of sqlite/0008.
CREATE TABLE checkpoints (
  session_id       TEXT PRIMARY KEY REFERENCES sessions (id) ON DELETE CASCADE,
  after_n          BIGINT NOT NULL,
  format_version   INTEGER NOT NULL,
  state            BYTEA NOT NULL,
  created_unix_s   DOUBLE PRECISION NOT NULL
);

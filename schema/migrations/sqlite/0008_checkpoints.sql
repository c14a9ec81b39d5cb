-- 0008: session checkpoints (issue 19). Each session's latest filter state (engine/session_state), the
-- state after its epoch after_n; a resume replays only the epochs after it. Deleted with its session.
CREATE TABLE checkpoints (
  session_id TEXT PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
  after_n INTEGER NOT NULL,
  format_version INTEGER NOT NULL,
  state BLOB NOT NULL,
  created_unix_s REAL NOT NULL
);

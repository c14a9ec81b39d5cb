-- 0004: epochs becomes an ordinary (rowid) table. Its rows carry the raw epoch and the estimate with
-- its explanation, about 1.9 KB: in a WITHOUT ROWID table (0001) that is far above the 1/20 of a
-- page such tables are made for, so most rows spilled into overflow pages and every insert
-- rewrote several pages. Here rows are appended to the rowid tree and the key (session_id, n)
-- lives in a small index. Columns, keys and indexes are unchanged.
CREATE TABLE epochs_0004 (
  session_id       TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  n                INTEGER NOT NULL,       -- 1, 2, ... in processing order (the replay order)
  seq              INTEGER,                -- client sequence number (NULL if not given)
  t_s              REAL NOT NULL,
  raw_json         TEXT NOT NULL,          -- the epoch as received
  estimate_json    TEXT NOT NULL,          -- the estimate with its explanation
  received_unix_s  REAL NOT NULL,
  PRIMARY KEY (session_id, n)
);
INSERT INTO epochs_0004 (session_id, n, seq, t_s, raw_json, estimate_json, received_unix_s)
  SELECT session_id, n, seq, t_s, raw_json, estimate_json, received_unix_s FROM epochs ORDER BY session_id, n;
DROP TABLE epochs;
ALTER TABLE epochs_0004 RENAME TO epochs;
CREATE UNIQUE INDEX epochs_by_seq ON epochs (session_id, seq) WHERE seq IS NOT NULL;
CREATE INDEX epochs_by_time ON epochs (session_id, t_s);

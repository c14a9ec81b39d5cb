-- 0003: versioned rule bases (issue 3). Every rule base the service has run is kept with its
-- files, so that a session's stored epochs replay through the rule base each of them was judged
-- by. A rule base is activated only after its check passed; sessions switch at an epoch boundary,
-- and each switch is recorded per session (rule_switches), so a restart replays the same verdicts.
CREATE TABLE rule_bases (
  version          TEXT PRIMARY KEY,       -- content hash (ClipsPrefilter::version) or 'pass-through'
  prefilter        TEXT NOT NULL,          -- 'clips' | 'pass-through'
  files_json       TEXT NOT NULL,          -- [{"name": "templates.clp", "text": "..."}, ...] in load order
  tests_json       TEXT NOT NULL DEFAULT '[]',  -- [{"name": "gnss.json", "text": "..."}, ...]
  source           TEXT NOT NULL,          -- 'config' (a directory at start) | 'upload'
  origin           TEXT NOT NULL DEFAULT '',    -- the directory, or the uploading key's id
  created_unix_s   REAL NOT NULL
);

CREATE TABLE rule_activations (
  n                INTEGER PRIMARY KEY AUTOINCREMENT,
  version          TEXT NOT NULL REFERENCES rule_bases (version),
  source           TEXT NOT NULL,          -- 'config' | 'upload'
  activated_by     TEXT NOT NULL DEFAULT '',    -- key id for uploads, 'start' for the configured one
  activated_unix_s REAL NOT NULL,
  report_json      TEXT NOT NULL DEFAULT '{}'   -- the check report that allowed it
);

CREATE TABLE rule_switches (
  session_id       TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  from_n           INTEGER NOT NULL,       -- the first epoch (n) judged by this version
  version          TEXT NOT NULL REFERENCES rule_bases (version),
  PRIMARY KEY (session_id, from_n)
) WITHOUT ROWID;

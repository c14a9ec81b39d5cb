-- 0009: the cluster (issue 19). A session's lease says which node runs it; its token increases at
-- every change of holder and fences that node's commits. `nodes` lists the nodes that registered
-- (SQLite: a node's row is deleted when its Storage closes; a lease whose holder has no row is free).
-- Times are the database's clock, seconds since 1970.
CREATE TABLE leases (
  session_id       TEXT PRIMARY KEY REFERENCES sessions (id) ON DELETE CASCADE,
  node_id          TEXT NOT NULL,          -- '' once released
  token            INTEGER NOT NULL,       -- fencing token
  expires_unix_s   REAL NOT NULL
);
CREATE INDEX leases_by_node ON leases (node_id);

CREATE TABLE nodes (
  node_id          TEXT PRIMARY KEY,
  started_unix_s   REAL NOT NULL,
  seen_unix_s      REAL NOT NULL
);

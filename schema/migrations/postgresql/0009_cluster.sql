-- 0009: the cluster (issue 19). A session's lease says which node runs it; its token increases at
-- every change of holder and fences that node's commits. `nodes` lists the nodes that registered
-- (PostgreSQL: a live node also holds an advisory lock on a dedicated connection; a lease whose
-- holder's lock is free may be taken). Times are the database's clock, seconds since 1970.
CREATE TABLE leases (
  session_id       TEXT PRIMARY KEY REFERENCES sessions (id) ON DELETE CASCADE,
  node_id          TEXT NOT NULL,          -- '' once released
  token            BIGINT NOT NULL,        -- fencing token
  expires_unix_s   DOUBLE PRECISION NOT NULL
);
CREATE INDEX leases_by_node ON leases (node_id);

CREATE TABLE nodes (
  node_id          TEXT PRIMARY KEY,
  started_unix_s   DOUBLE PRECISION NOT NULL,
  seen_unix_s      DOUBLE PRECISION NOT NULL
);

-- 0011: a lease lives as long as its holder's node. A node renews one row, its own in `nodes`
-- (expires_unix_s), instead of every lease it holds: renewals no longer lock the lease rows that
-- fenced commits lock, and their cost does not grow with the node's sessions. A lease is held by
-- leases.node_id while that node's expires_unix_s lies ahead (and its row exists);
-- leases.expires_unix_s is no longer read.
ALTER TABLE nodes ADD COLUMN expires_unix_s REAL NOT NULL DEFAULT 0;

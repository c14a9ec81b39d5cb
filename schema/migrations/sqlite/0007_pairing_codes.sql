-- 0007: pairing codes (issue 21). An operator creates a short-lived, single-use code for a user;
-- a phone exchanges it once for a device key of that user. Only the SHA-256 of the code is kept.
CREATE TABLE pairing_codes (
  id                TEXT PRIMARY KEY,          -- 'pc_' + 16 hex digits
  code_hash_hex     TEXT NOT NULL UNIQUE,      -- SHA-256 of the normalised code
  user_name         TEXT NOT NULL,             -- the device key's user
  label             TEXT NOT NULL DEFAULT '',  -- the device key's label
  created_by_key_id TEXT NOT NULL,             -- the operator's or admin's key
  created_unix_s    REAL NOT NULL,
  expires_unix_s    REAL NOT NULL,
  claimed_unix_s    REAL,                      -- NULL until claimed, then never again
  claimed_key_id    TEXT                       -- the device key it was exchanged for
);
CREATE INDEX pairing_codes_expiry ON pairing_codes (expires_unix_s);

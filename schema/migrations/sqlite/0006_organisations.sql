-- 0006: organisations (issue 20). A key, a building and a session belong to one organisation,
-- named by its text (1..64 of A-Z a-z 0-9 . _ -). An operator sees only its organisation's
-- sessions; admins see everything. Every key, building and session before this migration is the
-- default organisation's. A session's organisation is its building's (when opened in one), else
-- that of the key that opened it.
ALTER TABLE api_keys ADD COLUMN org TEXT NOT NULL DEFAULT 'default';
ALTER TABLE buildings ADD COLUMN org TEXT NOT NULL DEFAULT 'default';
ALTER TABLE sessions ADD COLUMN org TEXT NOT NULL DEFAULT 'default';
CREATE INDEX sessions_by_org ON sessions (org, id);
-- Retention looks for sessions by their last change.
CREATE INDEX sessions_by_updated ON sessions (updated_unix_s);

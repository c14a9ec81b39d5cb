-- 0010: a cluster's idle reaper looks for open sessions that no node runs and that have not changed
-- for the idle timeout (sessions opened and never streamed, or given up and never taken again);
-- this index reads only the open ones, oldest first, however many closed ones are kept.
CREATE INDEX open_sessions_by_updated ON sessions (updated_unix_s) WHERE state = 'open';

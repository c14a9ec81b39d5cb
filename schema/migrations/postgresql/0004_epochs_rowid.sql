-- 0004: in SQLite, epochs becomes an ordinary (rowid) table (its rows are too large for a WITHOUT
-- ROWID table). PostgreSQL's tables are heaps with separate indexes already: nothing changes here;
-- the version is kept so that both dialects number their migrations alike.
SELECT 1;

-- 0012: each epoch's prefilter decisions (every reading's verdict and sigma, the situation, the
-- flags; engine/prefilter_record), so that a replay (a rebuild, a takeover, the smoothed track)
-- plays back the decisions made live instead of running the knowledge base again. NULL for the
-- rows stored before, which a replay judges with their rule base as before.
ALTER TABLE epochs ADD COLUMN decisions bytea;

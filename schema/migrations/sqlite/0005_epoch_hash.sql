-- 0005: the SHA-256 (hex) of each epoch's canonical text (json_codec's canonical_epoch_text), so that
-- a resent seq is told apart from a reuse of the seq with other content (answered 409). Rows stored
-- before carry NULL: their hash is computed from raw_json when such a seq is resent.
ALTER TABLE epochs ADD COLUMN content_sha256 TEXT;

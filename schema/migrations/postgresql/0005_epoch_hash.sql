-- 0005: the SHA-256 (hex) of each epoch's canonical text (json_codec's canonical_epoch_text), so that
-- a resent seq is told apart from a reuse of the seq with other content (answered 409).
ALTER TABLE epochs ADD COLUMN content_sha256 TEXT;

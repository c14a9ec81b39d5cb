-- 0002: buildings, their levels, calibration campaigns (raw readings) and the characteristics
-- fitted from them (issue 4). At most one characteristic per building is active; a failed fit
-- stores nothing, so the previous one stays active. JSON texts are written by server/api_json.cpp.
CREATE TABLE buildings (
  id                      TEXT PRIMARY KEY,
  name                    TEXT NOT NULL,
  default_floor_height_m  REAL NOT NULL,
  created_unix_s          REAL NOT NULL
);

CREATE TABLE levels (
  building_id      TEXT NOT NULL REFERENCES buildings (id) ON DELETE CASCADE,
  ordinal          INTEGER NOT NULL,       -- 0 = ground, negative below (Apple / IMDF)
  name             TEXT NOT NULL DEFAULT '',
  height_m         REAL NOT NULL,          -- walking surface above the building's datum
  PRIMARY KEY (building_id, ordinal)
) WITHOUT ROWID;

CREATE TABLE calibration_campaigns (
  id               TEXT PRIMARY KEY,
  building_id      TEXT NOT NULL REFERENCES buildings (id) ON DELETE CASCADE,
  created_unix_s   REAL NOT NULL,
  readings_json    TEXT NOT NULL           -- the readings as uploaded (with resolved heights)
);
CREATE INDEX campaigns_by_building ON calibration_campaigns (building_id);

CREATE TABLE characteristics (
  id                      TEXT PRIMARY KEY,
  building_id             TEXT NOT NULL REFERENCES buildings (id) ON DELETE CASCADE,
  campaign_id             TEXT NOT NULL REFERENCES calibration_campaigns (id) ON DELETE CASCADE,
  model                   TEXT NOT NULL CHECK (model IN ('linear', 'parabolic', 'hyperbolic')),
  has_offset              INTEGER NOT NULL,
  coefficients_json       TEXT NOT NULL,   -- [b hPa, a hPa/m, c]
  covariance_json         TEXT NOT NULL,   -- 3x3, rows
  t_values_json           TEXT NOT NULL,   -- [t_b, t_a, t_c]
  t_critical              REAL NOT NULL,
  residual_rms_hpa        REAL NOT NULL,
  sigma0_hpa              REAL NOT NULL,
  degrees_of_freedom      INTEGER NOT NULL,
  readings                INTEGER NOT NULL,
  levels                  INTEGER NOT NULL,
  reference_height_m      REAL NOT NULL,
  reference_pressure_hpa  REAL NOT NULL,
  created_unix_s          REAL NOT NULL,
  active                  INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX characteristics_by_building ON characteristics (building_id, created_unix_s);
CREATE UNIQUE INDEX characteristics_one_active ON characteristics (building_id) WHERE active = 1;

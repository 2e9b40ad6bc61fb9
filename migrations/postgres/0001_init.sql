-- podokin schema, Postgres flavour. Ids are UUID text, times are Unix
-- milliseconds, JSON is text (CRATES.md trap 2: one schema readable through
-- sqlx's Any driver on both backends). Every row carries its clinic_id.
CREATE TABLE clinic (
  id TEXT PRIMARY KEY,
  name TEXT NOT NULL,
  created_ms BIGINT NOT NULL
);
CREATE TABLE api_key (
  id TEXT PRIMARY KEY,
  clinic_id TEXT NOT NULL REFERENCES clinic(id) ON DELETE CASCADE,
  role TEXT NOT NULL CHECK (role IN ('admin', 'uploader')),
  key_hash TEXT NOT NULL UNIQUE,
  label TEXT NOT NULL,
  created_ms BIGINT NOT NULL,
  revoked_ms BIGINT
);
CREATE TABLE patient (
  id TEXT PRIMARY KEY,
  clinic_id TEXT NOT NULL REFERENCES clinic(id) ON DELETE CASCADE,
  external_ref TEXT NOT NULL,
  body_mass_kg DOUBLE PRECISION NOT NULL,
  height_m DOUBLE PRECISION,
  sex TEXT,
  birth_year BIGINT,
  created_ms BIGINT NOT NULL,
  UNIQUE (clinic_id, external_ref)
);
CREATE TABLE trial (
  id TEXT PRIMARY KEY,
  clinic_id TEXT NOT NULL REFERENCES clinic(id) ON DELETE CASCADE,
  patient_id TEXT NOT NULL REFERENCES patient(id) ON DELETE CASCADE,
  side TEXT NOT NULL CHECK (side IN ('L', 'R')),
  condition TEXT NOT NULL,
  metadata TEXT NOT NULL,
  parse_summary TEXT NOT NULL,
  idempotency_key TEXT,
  created_ms BIGINT NOT NULL,
  UNIQUE (clinic_id, idempotency_key)
);
CREATE INDEX trial_patient ON trial (patient_id);
CREATE TABLE trial_file (
  trial_id TEXT NOT NULL REFERENCES trial(id) ON DELETE CASCADE,
  clinic_id TEXT NOT NULL,
  part TEXT NOT NULL,
  format TEXT NOT NULL,
  sha256_original TEXT NOT NULL,
  size_original BIGINT NOT NULL,
  removed_fields TEXT NOT NULL,
  content BYTEA NOT NULL,
  PRIMARY KEY (trial_id, part)
);
CREATE TABLE job (
  id TEXT PRIMARY KEY,
  clinic_id TEXT NOT NULL REFERENCES clinic(id) ON DELETE CASCADE,
  trial_id TEXT REFERENCES trial(id) ON DELETE CASCADE,
  kind TEXT NOT NULL,
  state TEXT NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
  params TEXT NOT NULL,
  progress DOUBLE PRECISION NOT NULL DEFAULT 0,
  attempts BIGINT NOT NULL DEFAULT 0,
  max_attempts BIGINT NOT NULL,
  run_after_ms BIGINT NOT NULL,
  lease_owner TEXT,
  lease_expires_ms BIGINT,
  fencing_token BIGINT NOT NULL DEFAULT 0,
  cancel_requested BIGINT NOT NULL DEFAULT 0,
  error TEXT,
  created_ms BIGINT NOT NULL,
  started_ms BIGINT,
  finished_ms BIGINT
);
CREATE INDEX job_claim ON job (state, run_after_ms, created_ms);
CREATE INDEX job_trial ON job (trial_id);
CREATE TABLE result (
  id TEXT PRIMARY KEY,
  clinic_id TEXT NOT NULL REFERENCES clinic(id) ON DELETE CASCADE,
  trial_id TEXT REFERENCES trial(id) ON DELETE CASCADE,
  job_id TEXT NOT NULL UNIQUE,
  kind TEXT NOT NULL,
  content TEXT NOT NULL,
  created_ms BIGINT NOT NULL
);
CREATE INDEX result_trial ON result (trial_id, kind);
CREATE TABLE audit (
  id BIGSERIAL PRIMARY KEY,
  clinic_id TEXT NOT NULL,
  key_id TEXT,
  action TEXT NOT NULL,
  patient_id TEXT,
  object_id TEXT,
  at_ms BIGINT NOT NULL
);
CREATE INDEX audit_clinic ON audit (clinic_id, id);

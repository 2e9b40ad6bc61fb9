-- Trial kind (CONVENTIONS.md "Upload metadata": `kind`): "walking" (the
-- default) or "static" (a standing trial that calibrates the patient's
-- sole). A column, not only the metadata JSON, so the queue can hold a
-- patient's estimates while a calibration of that patient is unfinished.
ALTER TABLE trial ADD COLUMN kind TEXT NOT NULL DEFAULT 'walking' CHECK (kind IN ('walking', 'static'));
CREATE INDEX trial_patient_kind ON trial (patient_id, kind);

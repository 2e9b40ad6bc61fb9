-- A patient's own foot model (issue 20 item 5): the .osim text podokin
-- built from CT landmarks (or a clinic uploaded), attached to a patient.
-- Attaching a new model detaches the previous one; a detached model is
-- kept (detached_ms set) because stored kinematics refer to the model they
-- were estimated with (`model_id` in the result). Erasing the patient
-- erases its models.
CREATE TABLE patient_model (
  id TEXT PRIMARY KEY,
  clinic_id TEXT NOT NULL REFERENCES clinic(id) ON DELETE CASCADE,
  patient_id TEXT NOT NULL REFERENCES patient(id) ON DELETE CASCADE,
  side TEXT NOT NULL,
  name TEXT NOT NULL,
  source TEXT NOT NULL,
  osim TEXT NOT NULL,
  report TEXT NOT NULL,
  created_ms BIGINT NOT NULL,
  detached_ms BIGINT
);
CREATE INDEX patient_model_patient ON patient_model (patient_id);

-- Per-trial sweeps of an insole study (`insole_study` jobs, issue 17): each
-- trial's sweep is kept as it finishes, fenced by the job's lease, so a
-- job re-claimed after its worker died resumes without redoing finished
-- trials. A table of its own: `result` holds one result per job.
CREATE TABLE study_sweep (
  job_id TEXT NOT NULL REFERENCES job(id) ON DELETE CASCADE,
  trial_id TEXT NOT NULL REFERENCES trial(id) ON DELETE CASCADE,
  clinic_id TEXT NOT NULL REFERENCES clinic(id) ON DELETE CASCADE,
  content TEXT NOT NULL,
  created_ms BIGINT NOT NULL,
  PRIMARY KEY (job_id, trial_id)
);
CREATE INDEX study_sweep_trial ON study_sweep (trial_id);

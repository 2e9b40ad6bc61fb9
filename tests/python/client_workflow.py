"""A clinic's workflow through a client that openapi-python-client generated
from the served /openapi.json (package `podokin_client` on PYTHONPATH; see
tests/python/api_client.sh). Nothing here speaks HTTP by hand.

Usage: client_workflow.py BASE_URL ADMIN_KEY SYNTH_DIR
(SYNTH_DIR from `podokin synth --out DIR --seed 3`: pressure.apd,
markers.trc, metadata.json)
"""

import io
import json
import sys
import time

from podokin_client import AuthenticatedClient
from podokin_client.api.insoles import create_prediction, get_patient_predictions, get_trial_predictions
from podokin_client.api.jobs import get_job
from podokin_client.api.patients import create_patient, get_patient
from podokin_client.api.trials import create_trial, get_kinematics, get_pressure_analysis, get_trial
from podokin_client.models import (
    GetKinematicsFormat,
    InsoleIn,
    JobOut,
    PatientIn,
    PredictionIn,
    Problem,
    TrialCreated,
    TrialUpload,
)
from podokin_client.types import File

base, key, synth = sys.argv[1:4]
client = AuthenticatedClient(base_url=base, token=key, timeout=60.0, raise_on_unexpected_status=True)
t_start = time.time()


def step(msg):
    print(f"client_workflow: {time.time() - t_start:6.1f} s  {msg}", flush=True)


def poll(job_id, timeout_s=900):
    t0 = time.time()
    while True:
        job = get_job.sync(id=job_id, client=client)
        assert isinstance(job, JobOut), job
        if job.state in ("succeeded", "failed", "cancelled"):
            assert job.state == "succeeded", f"job {job.kind} {job.state}: {job.error}"
            return job
        assert time.time() - t0 < timeout_s, f"job {job.kind} still {job.state} after {timeout_s} s"
        time.sleep(0.25)


# A patient.
r = create_patient.sync_detailed(client=client, body=PatientIn(external_ref="CW-001", body_mass_kg=72.0, height_m=1.78, sex="female"))
assert r.status_code == 201, (r.status_code, r.content)
patient = r.parsed
step(f"patient {patient.id} ({patient.external_ref}, {patient.body_mass_kg} kg)")

# A trial with pressure and markers, posted twice with one Idempotency-Key.
def upload():
    return create_trial.sync_detailed(
        id=patient.id,
        client=client,
        idempotency_key="cw-trial-1",
        body=TrialUpload(
            pressure=File(payload=io.BytesIO(open(f"{synth}/pressure.apd", "rb").read()), file_name="pressure.apd"),
            markers=File(payload=io.BytesIO(open(f"{synth}/markers.trc", "rb").read()), file_name="markers.trc"),
            metadata=open(f"{synth}/metadata.json").read(),
        ),
    )


r = upload()
assert r.status_code == 202, (r.status_code, r.content)
created = r.parsed
assert isinstance(created, TrialCreated), created
trial_id = created.trial.id
assert created.job.kind == "ingest"
step(f"trial {trial_id} accepted, ingest job {created.job.id} {created.job.state}")
again = upload()
assert again.status_code == 202 and again.parsed.trial.id == trial_id, "an idempotent re-post returns the first trial"
assert again.headers.get("idempotent-replayed") == "true"

# Its jobs: ingest, then the estimate it queues.
poll(created.job.id)
step("ingest succeeded")
detail = get_trial.sync(id=trial_id, client=client)
estimate = [j for j in detail.jobs if j.kind == "estimate"]
assert estimate, [j.kind for j in detail.jobs]
poll(estimate[-1].id)
step("estimate succeeded")

# The pressure analysis.
r = get_pressure_analysis.sync_detailed(id=trial_id, client=client)
assert r.status_code == 200, (r.status_code, r.content)
analysis = r.parsed.to_dict()
assert analysis, "an empty pressure analysis"
step(f"pressure analysis: {sorted(analysis)[:6]}")

# The kinematics as JSON and as an OpenSim .mot.
r = get_kinematics.sync_detailed(id=trial_id, client=client)
assert r.status_code == 200, (r.status_code, r.content[:200])
kin = json.loads(r.content)
assert kin, "empty kinematics"
step(f"kinematics JSON: {len(r.content)} bytes, keys {sorted(kin)[:6]}")
# openapi-python-client parses a response by its first media type only
# (application/json here), so the generated `sync_detailed` cannot return the
# text/plain .mot of the same operation; the generated request (URL, query,
# key) is sent through the generated client's own httpx client instead.
kwargs = get_kinematics._get_kwargs(id=trial_id, format_=GetKinematicsFormat.MOT)
raw = client.get_httpx_client().request(**kwargs)
assert raw.status_code == 200, (raw.status_code, raw.content[:200])
assert raw.headers["content-type"].startswith("text/plain"), raw.headers
mot = raw.text
assert "inDegrees=yes" in mot and "endheader" in mot, mot[:300]
rows = [line for line in mot.split("endheader", 1)[1].splitlines() if line.strip()]
step(f".mot: {len(rows) - 1} rows of {len(rows[0].split())} columns")

# A small insole prediction, polled.
r = create_prediction.sync_detailed(
    id=trial_id, client=client,
    body=PredictionIn(insoles=[InsoleIn(bending=30.0, torsion=2.0), InsoleIn(bending=60.0, torsion=4.0)]),
)
assert r.status_code == 202, (r.status_code, r.content)
assert r.headers["location"] == f"/v1/jobs/{r.parsed.id}"
assert r.parsed.kind == "predict"
poll(r.parsed.id)
step("predict succeeded")
r = get_trial_predictions.sync_detailed(id=trial_id, client=client)
assert r.status_code == 200, (r.status_code, r.content[:300])
pred = r.parsed.to_dict()
assert pred, "empty prediction"
step(f"trial prediction: keys {sorted(pred)[:8]}")
r = get_patient_predictions.sync_detailed(id=patient.id, client=client)
assert r.status_code == 200, (r.status_code, r.content[:300])
step("patient predictions read")

# The patient with its trial.
p = get_patient.sync(id=patient.id, client=client)
assert [t.id for t in p.trials] == [trial_id], p

# An error as a typed problem.
r = get_trial.sync_detailed(id="no-such-trial", client=client)
assert r.status_code == 404, r.status_code
assert isinstance(r.parsed, Problem), r.parsed
assert r.parsed.code == "not_found" and r.parsed.status == 404, r.parsed
assert r.headers["content-type"].startswith("application/problem+json")
step(f"unknown trial: {r.status_code} problem {r.parsed.code!r}: {r.parsed.detail}")
r = create_patient.sync_detailed(client=client, body=PatientIn(external_ref="CW-001", body_mass_kg=72.0))
assert r.status_code == 422 and isinstance(r.parsed, Problem) and r.parsed.code == "patient.exists", (r.status_code, r.parsed)
step(f"duplicate patient: {r.status_code} problem {r.parsed.code!r} field {r.parsed.field!r}")
unauth = AuthenticatedClient(base_url=base, token="wrong", timeout=30.0)
r = get_patient.sync_detailed(id=patient.id, client=unauth)
assert r.status_code == 401 and isinstance(r.parsed, Problem) and r.parsed.code == "auth.required", (r.status_code, r.parsed)
step("wrong key: 401 problem 'auth.required'")
print("client_workflow: passed")

"""Seeds a running podokin with real data for schemathesis (stdlib only).

Usage: python api_seed.py BASE_URL ADMIN_KEY SYNTH_DIR OUT.toml

Creates two patients (one to be erased by DELETE /v1/patients/{id}), uploads
SYNTH_DIR's pressure.apd, markers.trc and metadata.json as a trial of the
first, waits for its ingest and estimate jobs, runs a one-insole prediction
on it, creates an uploader key (to be revoked by DELETE /v1/keys/{id}), and
appends to OUT.toml (a schemathesis config) the overrides that pin each operation's path `id` to a real
one, so that generated calls reach the handlers instead of a 404.
"""

import json
import sys
import time
import urllib.error
import urllib.request
import uuid


def call(base, key, method, path, body=None, headers=None, raw=None):
    h = {"Authorization": "Bearer " + key}
    data = None
    if body is not None:
        data = json.dumps(body).encode()
        h["Content-Type"] = "application/json"
    if raw is not None:
        data, ct = raw
        h["Content-Type"] = ct
    h.update(headers or {})
    req = urllib.request.Request(base + path, method=method, data=data, headers=h)
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def multipart(parts):
    boundary = "podokin" + uuid.uuid4().hex
    out = b""
    for name, filename, content in parts:
        disp = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename else "")
        out += f"--{boundary}\r\nContent-Disposition: {disp}\r\n\r\n".encode() + content + b"\r\n"
    out += f"--{boundary}--\r\n".encode()
    return out, "multipart/form-data; boundary=" + boundary


def wait_job(base, key, job_id, timeout_s=600):
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        s, job = call(base, key, "GET", f"/v1/jobs/{job_id}")
        assert s == 200, (s, job)
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.2)
    raise SystemExit(f"api_seed: job {job_id} did not finish in {timeout_s} s")


def main():
    base, key, synth, out = sys.argv[1:5]
    s, p = call(base, key, "POST", "/v1/patients", {"external_ref": "ST-1", "body_mass_kg": 70.0})
    assert s == 201, (s, p)
    s, gone = call(base, key, "POST", "/v1/patients", {"external_ref": "ST-ERASE", "body_mass_kg": 60.0})
    assert s == 201, (s, gone)
    files = [
        ("metadata", None, open(f"{synth}/metadata.json", "rb").read()),
        ("pressure", "pressure.apd", open(f"{synth}/pressure.apd", "rb").read()),
        ("markers", "markers.trc", open(f"{synth}/markers.trc", "rb").read()),
    ]
    s, created = call(base, key, "POST", f"/v1/patients/{p['id']}/trials", raw=multipart(files))
    assert s == 202, (s, created)
    trial_id, ingest_id = created["trial"]["id"], created["job"]["id"]
    job = wait_job(base, key, ingest_id)
    assert job["state"] == "succeeded", job
    # The estimate job the ingest queued.
    s, trial = call(base, key, "GET", f"/v1/trials/{trial_id}")
    assert s == 200, (s, trial)
    for j in trial["jobs"]:
        if j["kind"] == "estimate":
            j = wait_job(base, key, j["id"])
            assert j["state"] == "succeeded", j
    s, pj = call(base, key, "POST", f"/v1/trials/{trial_id}/insole-predictions", {"insoles": [{"bending": 30, "torsion": 2}]})
    assert s == 202, (s, pj)
    pj = wait_job(base, key, pj["id"])
    assert pj["state"] == "succeeded", pj
    s, sj = call(base, key, "POST", "/v1/cohort/insole-study", {"insoles": [{"bending": 30, "torsion": 2}]})
    assert s == 202, (s, sj)
    sj = wait_job(base, key, sj["id"])
    assert sj["state"] == "succeeded", sj
    s, k = call(base, key, "POST", "/v1/keys", {"role": "uploader", "label": "to revoke"})
    assert s == 201, (s, k)
    ids = {
        "patient": p["id"], "erase_patient": gone["id"], "trial": trial_id, "job": ingest_id, "key": k["id"], "study": sj["id"],
    }
    by_op = {
        "patient": ["get_patient", "list_trials", "create_trial", "get_patient_predictions", "create_recommendation", "get_recommendation",
                    "get_calibration", "attach_model", "get_model", "detach_model"],
        "erase_patient": ["delete_patient"],
        "trial": ["get_trial", "get_pressure_analysis", "get_pressure", "get_kinematics", "create_prediction", "get_trial_predictions", "re_estimate"],
        "job": ["get_job", "cancel_job"],
        "key": ["revoke_key"],
        "study": ["get_insole_study"],
    }
    with open(out, "a") as f:
        for what, ops in by_op.items():
            for op in ops:
                f.write(f'[[operations]]\ninclude-operation-id = "{op}"\nparameters = {{ "path.id" = "{ids[what]}" }}\n\n')
    print("api_seed: " + json.dumps(ids), file=sys.stderr)


if __name__ == "__main__":
    main()

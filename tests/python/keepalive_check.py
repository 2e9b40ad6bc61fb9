"""An upload answered without reading its body (a replayed Idempotency-Key,
an unknown patient) must leave the kept-alive connection usable: the next
request on it is answered. Stdlib only, one connection, sent back to back
(deterministic, unlike a pooled client that may or may not notice a close).
Before the fix the server closed the connection after such an answer
without saying so, and the next request on it hit a broken pipe.

Usage: keepalive_check.py BASE_URL ADMIN_KEY SYNTH_DIR
"""

import http.client
import json
import sys
import urllib.parse

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from api_seed import multipart  # noqa: E402

base, key, synth = sys.argv[1:4]
u = urllib.parse.urlsplit(base)
auth = {"Authorization": "Bearer " + key}
conn = http.client.HTTPConnection(u.hostname, u.port, timeout=60)


def send(method, path, body=None, headers=None):
    conn.request(method, path, body=body, headers={**auth, **(headers or {})})
    r = conn.getresponse()
    r.read()
    return r.status


status = send("POST", "/v1/patients", json.dumps({"external_ref": "KEEPALIVE", "body_mass_kg": 70}), {"Content-Type": "application/json"})
assert status == 201, status
conn.request("GET", "/v1/patients?limit=1000", headers=auth)
patient = next(p for p in json.loads(conn.getresponse().read()) if p["external_ref"] == "KEEPALIVE")
parts = [(n, f, open(f"{synth}/{p}", "rb").read()) for n, f, p in
         [("metadata", None, "metadata.json"), ("pressure", "pressure.apd", "pressure.apd"), ("markers", "markers.trc", "markers.trc")]]
body, ct = multipart(parts)
for attempt in range(3):
    status = send("POST", f"/v1/patients/{patient['id']}/trials", body, {"Content-Type": ct, "Idempotency-Key": "keepalive-1"})
    assert status == 202, status
    assert send("GET", "/healthz") == 200
for attempt in range(3):
    assert send("POST", "/v1/patients/no-such-patient/trials", body, {"Content-Type": ct}) == 404
    assert send("GET", "/healthz") == 200
print("keepalive_check: passed (3 replays and 3 unknown-patient uploads, each followed by a request on the same connection)")

#!/usr/bin/env python3
"""Soak benchmark (issue 21 item 1): `podokin serve` in its own process,
driven for a bounded time by a load generator in this process (loopback
only), with every process' memory, open files, database connections and
the queue depth sampled every few seconds.

Load, all at once for the whole run:
- readers: threads that read a patient and a trial in turn
  (`GET /v1/patients/{id}`, `GET /v1/trials/{id}`), 20 ms apart each;
- an uploader: a synthetic trial with markers (`podokin synth`, four seeds
  in turn) every --upload-every s (10), each an ingest and then an estimate
  job;
- a sweeper: an insole prediction of three insoles on an early, estimated
  trial every --sweep-every s (120; a `predict` job: barefoot and three
  stance simulations).

Sampled every --sample-seconds: the server's and this generator's VmRSS
(/proc/PID/status), the server's open file descriptors (/proc/PID/fd), its
database connections (Postgres: pg_stat_activity rows of its database;
SQLite: descriptors open on the database file, its -wal and -shm), and the
queue depth (`podokin_queue_depth` in /metrics).

Writes into --out: samples.csv, soak.svg (the four series against time)
and summary.md (a table per process and resource: first, last, largest,
the least-squares slope over the second half of the run, and whether it is
within the plateau criterion of 1 MiB per 10 min; the requests by status).

Usage:
  python3 scripts/soak.py --bin PATH/TO/podokin --minutes 20 --out DIR
      [--postgres postgres://postgres@127.0.0.1:5432/test]
The Postgres form creates a fresh database next to the given one and drops
it at the end. Stdlib only.
"""

import argparse
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request

# One multipart encoder for the project's Python clients (the schemathesis
# seeder's).
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "python"))
from api_seed import multipart  # noqa: E402


def call(base, key, method, path, body=None, raw=None, timeout=60):
    headers = {"Authorization": "Bearer " + key}
    data = None
    if body is not None:
        data = json.dumps(body).encode()
        headers["Content-Type"] = "application/json"
    if raw is not None:
        data, headers["Content-Type"] = raw
    req = urllib.request.Request(base + path, method=method, data=data, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        try:
            return e.code, json.loads(e.read() or b"null")
        except ValueError:
            return e.code, None
    except (urllib.error.URLError, OSError) as e:
        return 0, str(e)


def rss_mib(pid):
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def fd_targets(pid):
    out = []
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                out.append(os.readlink(f"/proc/{pid}/fd/{fd}"))
            except OSError:
                pass
    except OSError:
        pass
    return out


class Counter:
    """Requests by (kind, status), shared by the load threads."""

    def __init__(self):
        self.lock = threading.Lock()
        self.by = {}

    def add(self, kind, status):
        with self.lock:
            self.by[(kind, status)] = self.by.get((kind, status), 0) + 1


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def start_server(args, db_url, port, log):
    cmd = [args.bin, "serve", "--database-url", db_url, "--bind", f"127.0.0.1:{port}", "--workers", str(args.workers), "--poll-ms", "100"]
    proc = subprocess.Popen(cmd, stdout=log, stderr=log, env={**os.environ, "RUST_LOG": "warn"})
    base = f"http://127.0.0.1:{port}"
    for _ in range(200):
        try:
            urllib.request.urlopen(base + "/healthz", timeout=1)
            return proc, base
        except OSError:
            time.sleep(0.1)
    proc.kill()
    raise SystemExit("soak: the server did not start")


def wait_job(base, key, job_id, stop, timeout_s=900):
    t0 = time.time()
    while time.time() - t0 < timeout_s and not stop.is_set():
        s, job = call(base, key, "GET", f"/v1/jobs/{job_id}")
        if s == 200 and job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.5)
    return None


def reader(base, key, patients, trials, counter, stop, i):
    n = i
    while not stop.is_set():
        if n % 2 == 0 or not trials:
            s, _ = call(base, key, "GET", f"/v1/patients/{patients[n % len(patients)]}")
            counter.add("read patient", s)
        else:
            s, _ = call(base, key, "GET", f"/v1/trials/{trials[n % len(trials)]}")
            counter.add("read trial", s)
        n += 1
        time.sleep(0.02)


def uploader(base, key, patients, trial_files, trials, counter, stop, every_s):
    n = 0
    while not stop.is_set():
        t0 = time.time()
        files = trial_files[n % len(trial_files)]
        s, created = call(base, key, "POST", f"/v1/patients/{patients[n % len(patients)]}/trials", raw=multipart(files))
        counter.add("upload", s)
        if s == 202:
            trials.append(created["trial"]["id"])
        n += 1
        stop.wait(max(0.0, every_s - (time.time() - t0)))


def sweeper(base, key, trials, counter, stop, every_s):
    insoles = [{"bending": 20, "torsion": 2}, {"bending": 60, "torsion": 6}, {"bending": 90, "torsion": 14}]
    n = 0
    while not stop.wait(every_s if n else min(every_s, 60.0)):
        if not trials:
            continue
        # an early trial: its estimate has long finished
        s, job = call(base, key, "POST", f"/v1/trials/{trials[n % min(len(trials), 8)]}/insole-predictions", {"insoles": insoles})
        counter.add("predict", s)
        n += 1


def sample(args, server, base, db, t_start):
    fds = fd_targets(server.pid)
    if db["kind"] == "postgres":
        q = f"SELECT count(*) FROM pg_stat_activity WHERE datname = '{db['name']}'"
        r = subprocess.run(["psql", db["admin"], "-Atc", q], capture_output=True, text=True)
        conns = int(r.stdout.strip() or -1) if r.returncode == 0 else -1
    else:
        conns = sum(1 for t in fds if os.path.basename(t).startswith(os.path.basename(db["path"])))
    queued = running = -1
    try:
        text = urllib.request.urlopen(base + "/metrics", timeout=10).read().decode()
        for line in text.splitlines():
            if line.startswith('podokin_queue_depth{state="queued"}'):
                queued = int(line.split()[-1])
            elif line.startswith('podokin_queue_depth{state="running"}'):
                running = int(line.split()[-1])
    except OSError:
        pass
    return {
        "t_s": round(time.time() - t_start, 1),
        "server_rss_mib": round(rss_mib(server.pid), 2),
        "generator_rss_mib": round(rss_mib(os.getpid()), 2),
        "server_fds": len(fds),
        "db_connections": conns,
        "queued": queued,
        "running": running,
    }


def slope_per_10min(rows, key):
    """Least-squares slope of key over the second half of the run, per 600 s."""
    half = [r for r in rows if r["t_s"] >= rows[-1]["t_s"] / 2]
    if len(half) < 3:
        return float("nan")
    xs = [r["t_s"] for r in half]
    ys = [r[key] for r in half]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    return 600.0 * sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else float("nan")


def svg(rows, path, title):
    series = [("server_rss_mib", "server VmRSS, MiB", "#c0392b"), ("generator_rss_mib", "generator VmRSS, MiB", "#2980b9"),
              ("server_fds", "server open files", "#27ae60"), ("db_connections", "database connections", "#8e44ad"),
              ("queued", "jobs queued", "#7f8c8d")]
    w, h, pad = 900, 170, 50
    t_max = max(r["t_s"] for r in rows) or 1.0
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{len(series) * h + 40}" font-family="sans-serif" font-size="12">',
             f'<text x="{pad}" y="20" font-size="14">{title}</text>']
    for k, (key, label, colour) in enumerate(series):
        y0 = 40 + k * h
        vals = [r[key] for r in rows]
        lo, hi = min(vals), max(vals)
        hi = hi if hi > lo else lo + 1
        pts = " ".join(f"{pad + (w - 2 * pad) * r['t_s'] / t_max:.1f},{y0 + h - 30 - (h - 50) * (r[key] - lo) / (hi - lo):.1f}" for r in rows)
        parts += [f'<rect x="{pad}" y="{y0}" width="{w - 2 * pad}" height="{h - 30}" fill="none" stroke="#ccc"/>',
                  f'<text x="{pad + 5}" y="{y0 + 14}">{label}: {lo:g} .. {max(vals):g}</text>',
                  f'<polyline fill="none" stroke="{colour}" stroke-width="1.5" points="{pts}"/>',
                  f'<text x="{pad}" y="{y0 + h - 15}">0 s</text><text x="{w - pad - 40}" y="{y0 + h - 15}">{t_max:.0f} s</text>']
    parts.append("</svg>")
    open(path, "w").write("\n".join(parts) + "\n")


def summary(rows, counter, args, backend, path, elapsed_s):
    lines = [f"Soak on {backend}: {elapsed_s / 60:.1f} min, `podokin serve` with {args.workers} workers in its own process, "
             f"{args.readers} reader threads, an upload every {args.upload_every} s, a 3-insole prediction every {args.sweep_every} s; "
             f"sampled every {args.sample_seconds} s ({len(rows)} samples).", "",
             "| series | first | last | largest | slope over the 2nd half, per 10 min | plateau (within 1 MiB / 10 min) |", "|---|---|---|---|---|---|"]
    for key, unit in (("server_rss_mib", "MiB"), ("generator_rss_mib", "MiB"), ("server_fds", ""), ("db_connections", ""), ("queued", "")):
        s = slope_per_10min(rows, key)
        verdict = ("yes" if abs(s) <= 1.0 else "**no**") if unit == "MiB" else ("no growth" if s < 0.5 else "**grows**")
        lines.append(f"| {key} | {rows[0][key]:g} {unit} | {rows[-1][key]:g} {unit} | {max(r[key] for r in rows):g} {unit} | {s:+.2f} {unit} | {verdict} |")
    lines += ["", "| requests | status | count |", "|---|---|---|"]
    failed = 0
    for (kind, status), n in sorted(counter.by.items()):
        lines.append(f"| {kind} | {status} | {n} |")
        if status not in (200, 201, 202, 503):
            failed += n
    lines += ["", f"Failed requests other than documented 503s: {failed}."]
    open(path, "w").write("\n".join(lines) + "\n")
    return failed


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", required=True)
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--postgres", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--readers", type=int, default=4)
    ap.add_argument("--upload-every", type=float, default=10.0)
    ap.add_argument("--sweep-every", type=float, default=120.0)
    ap.add_argument("--sample-seconds", type=float, default=5.0)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="podokin-soak.")
    if args.postgres:
        name = f"podokin_soak_{os.getpid()}"
        subprocess.run(["psql", args.postgres, "-c", f"CREATE DATABASE {name}"], check=True, capture_output=True)
        db = {"kind": "postgres", "name": name, "admin": args.postgres, "url": args.postgres.rsplit("/", 1)[0] + "/" + name}
    else:
        path = os.path.join(tmp, "soak.db")
        db = {"kind": "sqlite", "path": path, "url": f"sqlite://{path}"}
    backend = "Postgres" if args.postgres else "SQLite"
    key = subprocess.run([args.bin, "clinic", "create", "Soak clinic", "--database-url", db["url"]], check=True,
                         capture_output=True, text=True).stdout.strip().splitlines()[-1]
    trial_files = []
    for seed in (11, 12, 13, 14):
        d = os.path.join(tmp, f"synth{seed}")
        subprocess.run([args.bin, "synth", "--out", d, "--seed", str(seed)], check=True, capture_output=True)
        trial_files.append([("metadata", None, open(f"{d}/metadata.json", "rb").read()),
                            ("pressure", "pressure.apd", open(f"{d}/pressure.apd", "rb").read()),
                            ("markers", "markers.trc", open(f"{d}/markers.trc", "rb").read())])
    log = open(os.path.join(args.out, "server.log"), "w")
    server, base = start_server(args, db["url"], free_port(), log)
    patients = []
    for i in range(8):
        s, p = call(base, key, "POST", "/v1/patients", {"external_ref": f"SOAK-{i}", "body_mass_kg": 70.0})
        assert s == 201, (s, p)
        patients.append(p["id"])
    counter, stop, trials = Counter(), threading.Event(), []
    threads = [threading.Thread(target=reader, args=(base, key, patients, trials, counter, stop, i), daemon=True) for i in range(args.readers)]
    threads.append(threading.Thread(target=uploader, args=(base, key, patients, trial_files, trials, counter, stop, args.upload_every), daemon=True))
    threads.append(threading.Thread(target=sweeper, args=(base, key, trials, counter, stop, args.sweep_every), daemon=True))
    t_start = time.time()
    for t in threads:
        t.start()
    rows = []
    deadline = t_start + 60.0 * args.minutes
    try:
        while time.time() < deadline:
            rows.append(sample(args, server, base, db, t_start))
            r = rows[-1]
            print(f"soak {backend} {r['t_s']:7.1f} s: server {r['server_rss_mib']:.1f} MiB, generator {r['generator_rss_mib']:.1f} MiB, "
                  f"fds {r['server_fds']}, db conns {r['db_connections']}, queued {r['queued']}", file=sys.stderr, flush=True)
            if server.poll() is not None:
                raise SystemExit(f"soak: the server exited with {server.returncode} (see {args.out}/server.log)")
            time.sleep(max(0.0, args.sample_seconds - (time.time() - t_start - r["t_s"])))
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=90)
        elapsed = time.time() - t_start
        server.send_signal(signal.SIGTERM)
        try:
            server.wait(timeout=60)
        except subprocess.TimeoutExpired:
            server.kill()
        if args.postgres:
            subprocess.run(["psql", args.postgres, "-c", f"DROP DATABASE IF EXISTS {db['name']} WITH (FORCE)"], capture_output=True)
    with open(os.path.join(args.out, "samples.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    svg(rows, os.path.join(args.out, "soak.svg"), f"podokin soak on {backend}, {elapsed / 60:.1f} min")
    failed = summary(rows, counter, args, backend, os.path.join(args.out, "summary.md"), elapsed)
    print(open(os.path.join(args.out, "summary.md")).read())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

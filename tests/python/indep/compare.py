#!/usr/bin/env python
"""RMS difference per coordinate between a trial's truth.mot and other
motion files (podokin's kinematics.mot, OpenSim's ik_all.mot), over the
frames where the plate force is above 20 N (the stance) and on truth's
frame times (others are linearly interpolated onto them).

Usage: python compare.py TRIAL_DIR [NAME=path.mot ...]
Default: ik=TRIAL_DIR/ik_all.mot. Prints a table (deg; shank translations
in mm) and, with --json, one JSON object.
"""
import json
import sys

import numpy as np


def read_mot(path):
    with open(path) as f:
        lines = f.read().splitlines()
    deg = False
    i = 0
    for i, line in enumerate(lines):
        s = line.strip().lower()
        if s.startswith("indegrees"):
            deg = s.split("=")[1].strip() == "yes"
        if s == "endheader":
            break
    cols = lines[i + 1].split()
    data = np.array([[float(v) for v in l.split()] for l in lines[i + 2:] if l.strip()])
    return cols, data, deg


def as_dict(path):
    cols, data, deg = read_mot(path)
    out = {}
    for j, c in enumerate(cols):
        v = data[:, j]
        if c != "time" and not deg and c not in ("shank_tx", "shank_ty", "shank_tz"):
            v = np.degrees(v)
        out[c] = v
    return out


def stance_window(trial):
    """[t0, t1] where the generator's plate force exceeds 20 N."""
    try:
        z = np.load(trial + "/generator_series.npz")
        t, f = z["t"], z["force"]
        m = f > 20.0
        return float(t[m][0]), float(t[m][-1])
    except OSError:
        return -np.inf, np.inf


def rms_table(trial, others):
    truth = as_dict(trial + "/truth.mot")
    t0, t1 = stance_window(trial)
    t = truth["time"]
    res = {}
    for name, path in others.items():
        o = as_dict(path)
        m = (t >= max(t0, o["time"][0])) & (t <= min(t1, o["time"][-1]))
        row = {}
        for c, v in truth.items():
            if c == "time" or c not in o:
                continue
            est = np.interp(t[m], o["time"], o[c])
            scale = 1000.0 if c in ("shank_tx", "shank_ty", "shank_tz") else 1.0
            row[c] = float(np.sqrt(np.mean((est - v[m]) ** 2)) * scale)
        res[name] = row
    return res


def main(argv):
    as_json = "--json" in argv
    argv = [a for a in argv if a != "--json"]
    trial = argv[0].rstrip("/")
    others = {}
    for a in argv[1:]:
        k, v = a.split("=", 1)
        others[k] = v
    if not others:
        others = {"ik": trial + "/ik_all.mot"}
    res = rms_table(trial, others)
    if as_json:
        print(json.dumps(res))
        return
    names = list(res)
    coords = list(next(iter(res.values())).keys())
    print("coordinate".ljust(18) + "".join(n.rjust(10) for n in names))
    for c in coords:
        print(c.ljust(18) + "".join(f"{res[n].get(c, float('nan')):10.2f}" for n in names))


if __name__ == "__main__":
    main(sys.argv[1:])

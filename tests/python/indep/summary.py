#!/usr/bin/env python
"""Load figures of generated trials: peak plate force / body weight, and the
load each region of the sole carries (mean and peak, in body weights) in
each stance phase of docs/method.md section 7 (P1 0-16 %, P2 17-42 %, P3
43-66 %, P4 67-100 %), from each trial's generator_series.npz (the clean
force of the generator's own sole, before sensor noise).

Usage: python summary.py DIR/subject_1 [DIR/subject_2 ...] [--json]
"""
import glob
import json
import os
import sys

import numpy as np

REGIONS = ["calcaneus", "midfoot", "forefoot", "toes"]
PHASES = {"P1": (0.0, 0.16), "P2": (0.17, 0.42), "P3": (0.43, 0.66), "P4": (0.67, 1.0)}


def trial_summary(d):
    z = np.load(os.path.join(d, "generator_series.npz"))
    tj = json.load(open(os.path.join(d, "truth.json")))
    bw = tj["body_weight_n"]
    t = z["t"]
    s = (t - tj["stance_start_s"]) / (tj["stance_end_s"] - tj["stance_start_s"])
    out = {"peak_force_bw": float(z["force"].max() / bw),
           "first_peak_bw": float(z["force"][s < 0.5].max() / bw),
           "second_peak_bw": float(z["force"][s >= 0.5].max() / bw),
           "phases": {}}
    for ph, (a, b) in PHASES.items():
        m = (s >= a) & (s <= b)
        tot = z["force"][m]
        out["phases"][ph] = {r: {"mean_bw": float(z["force_" + r][m].mean() / bw),
                                 "peak_bw": float(z["force_" + r][m].max() / bw),
                                 "share": float(z["force_" + r][m].sum() / max(tot.sum(), 1e-9))}
                             for r in REGIONS}
    return out


def main(argv):
    as_json = "--json" in argv
    dirs = [a for a in argv if a != "--json"]
    res = {}
    for sd in dirs:
        for d in sorted(glob.glob(os.path.join(sd, "walk_*"))):
            res[d] = trial_summary(d)
    if as_json:
        print(json.dumps(res, indent=1))
        return
    peaks = np.array([r["peak_force_bw"] for r in res.values()])
    p1 = np.array([r["first_peak_bw"] for r in res.values()])
    p2 = np.array([r["second_peak_bw"] for r in res.values()])
    print(f"{len(res)} walks: peak force {peaks.mean():.2f} BW (range {peaks.min():.2f}-{peaks.max():.2f}); "
          f"first peak {p1.mean():.2f}, second peak {p2.mean():.2f} BW")
    print("share of the phase's force impulse per region, mean over walks (peak force in BW):")
    print("phase  " + "".join(r.rjust(20) for r in REGIONS))
    for ph in PHASES:
        row = ph.ljust(7)
        for r in REGIONS:
            sh = np.mean([v["phases"][ph][r]["share"] for v in res.values()])
            pk = np.mean([v["phases"][ph][r]["peak_bw"] for v in res.values()])
            row += f"{100 * sh:12.0f} % ({pk:4.2f})"
        print(row)


if __name__ == "__main__":
    main(sys.argv[1:])

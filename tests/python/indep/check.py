#!/usr/bin/env python
"""Self-check of the independent generator, for CI (subject 201 of the CI
seeds 201-203; docs/independent-trials.md).

Usage: python check.py --model foot.osim [--podokin PATH] [--side R|L]

1. Writes subject 201 (static + 1 walk) with --ideal-markers: OpenSim IK
   with all markers must recover truth.mot (every rotation within 0.5 deg
   RMS, translations within 1 mm) — checks the conventions between the
   files and the model; with --podokin, `podokin estimate --marker-set mo`
   must recover it too (0.2 deg), and `podokin calibrate` must read the
   static trial.
2. Writes subject 201 (static + 1 walk) as a normal trial: the walk's plate
   force peaks at 1.05-1.3 body weights, the static trial carries 0.4-0.6.
Exits 1 on the first failure, printing what failed.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import compare  # noqa: E402
import generate  # noqa: E402


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--podokin")
    ap.add_argument("--side", default="R", choices=["R", "L"])
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        ideal = os.path.join(tmp, "ideal")
        generate.main(["--model", a.model, "--out", ideal, "--subjects", "201", "--trials", "1",
                       "--ideal-markers", "--side", a.side])
        walk = os.path.join(ideal, "subject_201", "walk_01")
        static = os.path.join(ideal, "subject_201", "static")
        for name in ("pressure.apd", "markers.trc", "truth.mot", "metadata.json", "truth.json", "grf.mot",
                     "ik_all.mot"):
            if not os.path.isfile(os.path.join(walk, name)):
                fail(f"missing {name}")
        others = {"ik": os.path.join(walk, "ik_all.mot")}
        if a.podokin:
            est = os.path.join(tmp, "est")
            subprocess.run([a.podokin, "estimate", "--pressure", os.path.join(walk, "pressure.apd"),
                            "--markers", os.path.join(walk, "markers.trc"), "--marker-set", "mo",
                            "--out", est], check=True, stdout=subprocess.DEVNULL)
            others["mo"] = os.path.join(est, "kinematics.mot")
            subj = json.load(open(os.path.join(ideal, "subject_201", "subject.json")))
            subprocess.run([a.podokin, "calibrate", "--pressure", os.path.join(static, "pressure.apd"),
                            "--markers", os.path.join(static, "markers.trc"),
                            "--body-mass", str(subj["body_mass_kg"]), "--out", os.path.join(tmp, "cal")],
                           check=True, stdout=subprocess.DEVNULL)
            if not os.path.isfile(os.path.join(tmp, "cal", "sole.json")):
                fail("podokin calibrate wrote no sole.json")
        rms = compare.rms_table(walk, others)
        for who, row in rms.items():
            lim_rot = 0.5 if who == "ik" else 0.2
            for c, v in row.items():
                lim = 1.0 if c in ("shank_tx", "shank_ty", "shank_tz") else lim_rot
                if not v <= lim:
                    fail(f"{who} vs truth on {c}: RMS {v:.3f} > {lim} (ideal markers)")
        normal = os.path.join(tmp, "normal")
        generate.main(["--model", a.model, "--out", normal, "--subjects", "201", "--trials", "1", "--no-ik",
                       "--side", a.side])
        tw = json.load(open(os.path.join(normal, "subject_201", "walk_01", "truth.json")))
        ts = json.load(open(os.path.join(normal, "subject_201", "static", "truth.json")))
        if not 1.05 <= tw["peak_force_bw"] <= 1.3:
            fail(f"walk peak force {tw['peak_force_bw']:.2f} BW")
        if not 0.4 <= ts["peak_force_bw"] <= 0.6:
            fail(f"static force {ts['peak_force_bw']:.2f} BW")
    print("ok: ideal-marker IK" + (" and podokin MO" if a.podokin else "") + " recover the truth; forces in range")


if __name__ == "__main__":
    main(sys.argv[1:])

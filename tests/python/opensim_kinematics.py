"""OpenSim 4.6 as referee for podokin's kinematics (issue 4).

Usage: python opensim_kinematics.py CASE_DIR [CASE_DIR ...]

Each CASE_DIR holds what podokin wrote:
  model.osim    the model (podokin's export, or a hand-written fixture)
  poses.csv     header = coordinate names, one pose per row (rad / m)
  markers.csv   header = <marker>_x,<marker>_y,<marker>_z ..., podokin's
                marker positions in the lab (ground) frame, m, per pose
  expect.json   optional: {"coordinates": N, "markers": [names]} that the
                model must show after OpenSim loads it
  ligaments.csv optional: header = ligament names, podokin's path length of
                each (m) at every pose of poses.csv

For every case the script
  1. loads model.osim in OpenSim, checks expect.json, and compares
     OpenSim's marker positions with podokin's at every pose (max |error|
     must be <= 1e-9 m);
     and, with ligaments.csv, OpenSim's Ligament path lengths with
     podokin's (max |error| <= 1e-9 m), writing OpenSim's lengths to
     opensim_ligaments.csv;
  2. writes OpenSim's own serialisation of the loaded model
     (opensim_written.osim) plus 200 seeded random poses within the
     coordinate ranges (opensim_poses.csv) and OpenSim's marker positions
     there (opensim_markers.csv), for podokin's import to be checked
     against (the Rust test does that part).
Prints one JSON line per case; exits 1 when any check fails.
"""
import csv
import json
import os
import sys

import numpy as np
import opensim as osim

TOL = 1e-9


def read_csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]], dtype=float)


def marker_positions(model, state, names):
    out = []
    mset = model.getMarkerSet()
    for n in names:
        p = mset.get(n).getLocationInGround(state)
        out.extend([p.get(0), p.get(1), p.get(2)])
    return out


def set_pose(model, state, names, values):
    cs = model.getCoordinateSet()
    for n, v in zip(names, values):
        cs.get(n).setValue(state, float(v), False)
    model.realizePosition(state)


def check_ligaments(model, state, case, coord_names, poses, lig_path, result):
    """OpenSim's Ligament lengths at podokin's poses against podokin's."""
    lnames, podokin = read_csv(lig_path)
    forces = model.getForceSet()
    ligs = []
    for n in lnames:
        lig = osim.Ligament.safeDownCast(forces.get(n)) if forces.contains(n) else None
        if lig is None:
            result["problems"].append(f"ligament {n} missing in OpenSim")
            return
        ligs.append(lig)
    max_err = 0.0
    with open(os.path.join(case, "opensim_ligaments.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(lnames)
        for q, ref in zip(poses, podokin):
            set_pose(model, state, coord_names, q)
            got = np.array([lig.getLength(state) for lig in ligs])
            w.writerow([repr(float(v)) for v in got])
            max_err = max(max_err, float(np.max(np.abs(got - ref))))
    result["ligaments"] = len(ligs)
    result["ligament_max_error_m"] = max_err
    if not max_err <= TOL:
        result["problems"].append(f"max ligament length error {max_err:.3e} m > {TOL}")


def run_case(case):
    result = {"case": os.path.basename(case), "ok": True, "problems": []}
    model = osim.Model(os.path.join(case, "model.osim"))
    state = model.initSystem()
    ncoord = model.getCoordinateSet().getSize()
    marker_names = [model.getMarkerSet().get(i).getName() for i in range(model.getMarkerSet().getSize())]
    result["coordinates"] = ncoord
    result["markers"] = len(marker_names)
    expect_path = os.path.join(case, "expect.json")
    if os.path.exists(expect_path):
        with open(expect_path) as f:
            expect = json.load(f)
        if expect.get("coordinates") is not None and expect["coordinates"] != ncoord:
            result["problems"].append(f"{ncoord} coordinates, expected {expect['coordinates']}")
        missing = [m for m in expect.get("markers", []) if m not in marker_names]
        if missing:
            result["problems"].append(f"markers missing in OpenSim: {missing}")
    # 1. podokin's positions vs OpenSim's.
    coord_names, poses = read_csv(os.path.join(case, "poses.csv"))
    mheader, podokin = read_csv(os.path.join(case, "markers.csv"))
    mnames = [h[:-2] for h in mheader[::3]]
    max_err = 0.0
    for q, ref in zip(poses, podokin):
        set_pose(model, state, coord_names, q)
        got = np.array(marker_positions(model, state, mnames))
        max_err = max(max_err, float(np.max(np.abs(got - ref))))
    result["poses"] = int(len(poses))
    result["max_error_m"] = max_err
    if len(poses) < 200:
        result["problems"].append(f"only {len(poses)} poses")
    if not max_err <= TOL:
        result["problems"].append(f"max marker error {max_err:.3e} m > {TOL}")
    lig_path = os.path.join(case, "ligaments.csv")
    if os.path.exists(lig_path):
        check_ligaments(model, state, case, coord_names, poses, lig_path, result)
    # 2. OpenSim-written model and OpenSim's positions at its own poses.
    model.printToXML(os.path.join(case, "opensim_written.osim"))
    rng = np.random.default_rng(20261213)
    cs = model.getCoordinateSet()
    names = [cs.get(i).getName() for i in range(cs.getSize())]
    lo = np.array([max(cs.get(i).getRangeMin(), -1.0 if cs.get(i).getMotionType() == 2 else -1e9) for i in range(len(names))])
    hi = np.array([min(cs.get(i).getRangeMax(), 1.0 if cs.get(i).getMotionType() == 2 else 1e9) for i in range(len(names))])
    with open(os.path.join(case, "opensim_poses.csv"), "w", newline="") as fp, \
            open(os.path.join(case, "opensim_markers.csv"), "w", newline="") as fm:
        wp, wm = csv.writer(fp), csv.writer(fm)
        wp.writerow(names)
        wm.writerow([f"{m}_{a}" for m in marker_names for a in "xyz"])
        for _ in range(200):
            q = lo + (hi - lo) * rng.random(len(names))
            set_pose(model, state, names, q)
            wp.writerow([repr(float(v)) for v in q])
            wm.writerow([repr(float(v)) for v in marker_positions(model, state, marker_names)])
    result["ok"] = not result["problems"]
    return result


def main():
    ok = True
    for case in sys.argv[1:]:
        try:
            r = run_case(case)
        except Exception as e:  # report, do not hide
            r = {"case": case, "ok": False, "problems": [f"{type(e).__name__}: {e}"]}
        ok &= r["ok"]
        print(json.dumps(r))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()

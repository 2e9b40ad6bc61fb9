"""OpenSim 4.6 as referee for podokin's dynamics (issue 6).

Usage: python opensim_dynamics.py CASE_DIR
       python opensim_dynamics.py --bushing CASE_DIR

CASE_DIR holds what podokin wrote:
  model.osim      podokin's export of the model (no contact, no forces)
  forces.json     {"coordinates": [names, podokin order],
                   "ligaments": [{"name", "points": [[body, x, y, z], ...],
                                  "slack_length", "linear_stiffness"}],
                   "bushing": {"frame1": {"body", "orientation": [a, b, c]},
                               "frame2": {...}, "rotational_stiffness": [kx, ky, kz]}}
  id_states.csv   header q:<name>..., u:<name>..., udot:<name>...; one state per row
  forward.json    {"q0": [...], "u0": [...], "times": [...], "accuracy": a}

The script adds the ligaments as Blankevoort1991Ligament (damping 0,
transition strain 2 e_l = 0.06) and the insole as a BushingForce between two
PhysicalOffsetFrames (rotational stiffness only), then
  1. feeds InverseDynamicsSolver each (q, u, udot) and writes the
     generalised forces in podokin's coordinate order to opensim_tau.csv;
  2. runs a forward simulation (no actuators) from (q0, u0) with the
     Manager at the given accuracy and writes q at the given times to
     opensim_traj.csv (first column t).
Comparison and tolerances live in the Rust test (tests/dynamics_opensim.rs).
Prints one JSON line with timings.

With --bushing (the insole mechanism, tests/insoles_opensim.rs), CASE_DIR
holds model.osim, forces.json (with a bushing) and
  bushing_states.csv  header q:<name>..., u:<name>...; one state per row
and the script writes opensim_bushing.csv, one row per state:
  deflection_x, _y, _z   BushingForce::computeDeflection, rotations (rad:
                         body-fixed X-Y-Z angles of frame2 in frame1)
  moment_f1_x, _y, _z    the record value "<frame2>.torque.X/Y/Z" (the
                         bushing's moment on frame2, expressed in ground)
                         re-expressed in frame1 with
                         Ground::expressVectorInAnotherFrame (N m)
  moment_g_x, _y, _z     that record value as OpenSim gives it (ground)
"""
import csv
import json
import os
import sys
import time

import opensim as osim


def add_forces(model, spec):
    """Adds forces.json's ligaments (Blankevoort1991Ligament, no damping)
    and bushing (BushingForce between two PhysicalOffsetFrames, rotational
    stiffness only) to `model`. Shared with opensim_stance.py."""
    bodies = model.getBodySet()
    for lig in spec["ligaments"]:
        bl = osim.Blankevoort1991Ligament()
        bl.setName(lig["name"] + "_blankevoort")
        path = osim.GeometryPath.safeDownCast(bl.updPath())
        for k, (body, x, y, z) in enumerate(lig["points"]):
            path.appendNewPathPoint(
                "%s_p%d" % (lig["name"], k), bodies.get(body), osim.Vec3(x, y, z)
            )
        bl.set_slack_length(lig["slack_length"])
        bl.set_linear_stiffness(lig["linear_stiffness"])
        bl.set_transition_strain(lig.get("transition_strain", 0.06))
        bl.set_damping_coefficient(0.0)
        model.addForce(bl)
    b = spec.get("bushing")
    if b is not None:
        frames = []
        for key in ("frame1", "frame2"):
            fr = osim.PhysicalOffsetFrame()
            fr.setName("bushing_" + key)
            fr.setParentFrame(bodies.get(b[key]["body"]))
            fr.set_translation(osim.Vec3(0, 0, 0))
            a = b[key]["orientation"]
            fr.set_orientation(osim.Vec3(a[0], a[1], a[2]))
            bodies.get(b[key]["body"]).addComponent(fr)
            frames.append(fr)
        k = b["rotational_stiffness"]
        model.addForce(
            osim.BushingForce(
                "insole",
                frames[0],
                frames[1],
                osim.Vec3(0, 0, 0),
                osim.Vec3(k[0], k[1], k[2]),
                osim.Vec3(0, 0, 0),
                osim.Vec3(0, 0, 0),
            )
        )


def bushing_mode(case):
    with open(os.path.join(case, "forces.json")) as f:
        spec = json.load(f)
    if spec.get("bushing") is None:
        raise SystemExit("forces.json has no bushing")
    model = osim.Model(os.path.join(case, "model.osim"))
    add_forces(model, spec)
    state = model.initSystem()
    names = spec["coordinates"]
    cs = model.getCoordinateSet()
    bushing = osim.BushingForce.safeDownCast(model.getForceSet().get("insole"))
    frame1 = bushing.getFrame1()
    labels = bushing.getRecordLabels()
    labels = [labels.get(i) for i in range(labels.getSize())]
    frame2_name = bushing.getFrame2().getName()
    torque_at = [
        labels.index("insole.%s.torque.%s" % (frame2_name, a)) for a in ("X", "Y", "Z")
    ]
    with open(os.path.join(case, "bushing_states.csv")) as f:
        rows = list(csv.reader(f))
    nq = len(names)
    if rows[0] != ["q:" + n for n in names] + ["u:" + n for n in names]:
        raise SystemExit("bushing_states.csv header differs from the coordinates")
    out = []
    for r in rows[1:]:
        v = [float(x) for x in r]
        for n, x in zip(names, v[:nq]):
            cs.get(n).setValue(state, x, False)
        for n, x in zip(names, v[nq : 2 * nq]):
            cs.get(n).setSpeedValue(state, x)
        model.realizeDynamics(state)
        d = bushing.computeDeflection(state)
        rec = bushing.getRecordValues(state)
        tg = osim.Vec3(*[rec.get(i) for i in torque_at])
        t1 = model.getGround().expressVectorInAnotherFrame(state, tg, frame1)
        out.append(
            [d.get(i) for i in range(3)]
            + [t1.get(i) for i in range(3)]
            + [tg.get(i) for i in range(3)]
        )
    with open(os.path.join(case, "opensim_bushing.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["deflection_x", "deflection_y", "deflection_z"]
            + ["moment_f1_x", "moment_f1_y", "moment_f1_z"]
            + ["moment_g_x", "moment_g_y", "moment_g_z"]
        )
        for r in out:
            w.writerow(["%.17g" % x for x in r])
    print(json.dumps({"case": case, "bushing_states": len(out)}))


def main(case):
    with open(os.path.join(case, "forces.json")) as f:
        spec = json.load(f)
    model = osim.Model(os.path.join(case, "model.osim"))
    add_forces(model, spec)
    state = model.initSystem()
    names = spec["coordinates"]
    cs = model.getCoordinateSet()
    if sorted(cs.get(i).getName() for i in range(cs.getSize())) != sorted(names):
        raise SystemExit("coordinate sets differ")
    # Mobility (U) index of each coordinate: set one speed, see where it lands.
    nq = len(names)
    tree = [None] * nq
    for n in names:
        for m in names:
            cs.get(m).setSpeedValue(state, 0.0)
        cs.get(n).setSpeedValue(state, 1.0)
        uvec = state.getU()
        hits = [i for i in range(uvec.size()) if uvec.get(i) == 1.0]
        if len(hits) != 1:
            raise SystemExit("cannot locate the speed of %s" % n)
        tree[hits[0]] = n

    def set_state(q, u):
        for n, v in zip(names, q):
            cs.get(n).setValue(state, float(v), False)
        for n, v in zip(names, u):
            cs.get(n).setSpeedValue(state, float(v))
        model.realizeVelocity(state)

    # 1. Inverse dynamics.
    with open(os.path.join(case, "id_states.csv")) as f:
        rows = list(csv.reader(f))
    nq = len(names)
    solver = osim.InverseDynamicsSolver(model)
    t0 = time.time()
    out_rows = []
    for r in rows[1:]:
        v = [float(x) for x in r]
        q, u, udot = v[:nq], v[nq : 2 * nq], v[2 * nq : 3 * nq]
        set_state(q, u)
        udot_tree = osim.Vector(nq, 0.0)
        for i, n in enumerate(tree):
            udot_tree.set(i, udot[names.index(n)])
        tau_tree = solver.solve(state, udot_tree)
        out_rows.append([tau_tree.get(tree.index(n)) for n in names])
    t_id = time.time() - t0
    with open(os.path.join(case, "opensim_tau.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for r in out_rows:
            w.writerow(["%.17g" % x for x in r])

    # 2. Forward simulation.
    with open(os.path.join(case, "forward.json")) as f:
        fw = json.load(f)
    state = model.initSystem()
    set_state(fw["q0"], fw["u0"])
    state.setTime(0.0)
    manager = osim.Manager(model)
    manager.setIntegratorAccuracy(fw.get("accuracy", 1e-10))
    manager.initialize(state)
    t0 = time.time()
    traj = []
    for t in fw["times"]:
        if t > 0.0:
            state = manager.integrate(t)
        traj.append([t] + [cs.get(n).getValue(state) for n in names])
    t_fw = time.time() - t0
    with open(os.path.join(case, "opensim_traj.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time"] + names)
        for r in traj:
            w.writerow(["%.17g" % x for x in r])
    print(json.dumps({"case": case, "id_states": len(out_rows), "id_s": t_id, "forward_s": t_fw}))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--bushing":
        bushing_mode(sys.argv[2])
    elif len(sys.argv) == 2:
        main(sys.argv[1])
    else:
        raise SystemExit(__doc__)

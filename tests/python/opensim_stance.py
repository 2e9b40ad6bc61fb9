"""OpenSim 4.6 replay of one podokin stance simulation (issue 6): its time
and its accuracy against the reference, for the benchmark and the test.

Usage: python opensim_stance.py CASE_DIR [END_TIME_S | check]

CASE_DIR holds the files of podokin::insoles::opensim::case (its module
docs describe every choice and mismatch):
  model.osim    the exported model
  forces.json   ligaments (Blankevoort1991Ligament), optional insole bushing
                (BushingForce), as tests/python/opensim_dynamics.py reads them
  stance.json   reference (frames and a dense grid), controller gains,
                coordinate limits, ground height and smooth spheres

The model: shank coordinates prescribed with SimmSplines of the dense q_ref;
each foot coordinate driven by a CoordinateActuator (optimal force 1) under a
PrescribedController with control tau_ref(t) + kp q_ref(t) + kv qd_ref(t)
(piecewise linear on the dense grid) plus an ExpressionBasedCoordinateForce
"-kp*q-kv*qdot" (together podokin's controller); ligaments; bushing;
CoordinateLimitForce per foot coordinate; a ContactHalfSpace on ground at the
ground height (lab y up: the half-space frame's x axis points down,
orientation (0, 0, -pi/2)); a ContactSphere + SmoothSphereHalfSpaceForce per
fitted sphere.

Run: Manager forward simulation from the reference's first state to
END_TIME_S (default stance.json's end_time_s) with the integrator and
accuracy of stance.json (RungeKuttaMerson, 1e-4: podokin's ROS2 rtol).
Wall clock of model building + initSystem ("init_s") and of the integration
only ("opensim_stance_s") are separate. q at the frame times goes to
opensim_q.csv (first column t). Prints one JSON line:
{"opensim_stance_s", "init_s", "steps", "frames", "end_time_s",
 "rms_vs_reference_deg": {coordinate: deg}, "accuracy", "integrator"}.
"""
import csv
import json
import math
import os
import sys
import time

import opensim as osim

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from opensim_dynamics import add_forces  # noqa: E402  (one home for forces.json)


def build(case, st):
    with open(os.path.join(case, "forces.json")) as f:
        spec = json.load(f)
    model = osim.Model(os.path.join(case, "model.osim"))
    add_forces(model, spec)
    cs = model.getCoordinateSet()
    names = st["coordinates"]
    dense = st["dense"]
    td = dense["t"]
    # Shank: prescribed.
    for n in st["shank"]:
        i = names.index(n)
        sp = osim.SimmSpline()
        for t, q in zip(td, dense["q_ref"]):
            sp.addPoint(t, q[i])
        c = cs.get(n)
        c.setPrescribedFunction(sp)
        c.setDefaultIsPrescribed(True)
    # Foot: actuators + prescribed controls + feedback part as a force.
    kp, kv = st["controllers"]["kp"], st["controllers"]["kv"]
    ctrl = osim.PrescribedController()
    ctrl.setName("reference_torques")
    acts = []
    for j, n in enumerate(st["foot"]):
        i = names.index(n)
        a = osim.CoordinateActuator(n)
        a.setName("tau_" + n)
        a.setOptimalForce(1.0)
        a.setMinControl(-math.inf)
        a.setMaxControl(math.inf)
        model.addForce(a)
        acts.append(a)
        ctrl.addActuator(a)
        f = osim.PiecewiseLinearFunction()
        for t, q, qd, tau in zip(td, dense["q_ref"], dense["qd_ref"], dense["tau_ref_foot"]):
            f.addPoint(t, tau[j] + kp * q[i] + kv * qd[i])
        ctrl.prescribeControlForActuator("tau_" + n, f)
        fb = osim.ExpressionBasedCoordinateForce(n, "-%r*q-%r*qdot" % (kp, kv))
        fb.setName("feedback_" + n)
        model.addForce(fb)
    model.addController(ctrl)
    for lim in st["limits"]:
        clf = osim.CoordinateLimitForce(
            lim["coordinate"],
            lim["upper_limit_deg"],
            lim["stiffness_n_m_per_deg"],
            lim["lower_limit_deg"],
            lim["stiffness_n_m_per_deg"],
            lim["damping_n_m_s_per_deg"],
            lim["transition_deg"],
        )
        clf.setName("limit_" + lim["coordinate"])
        model.addForce(clf)
    # Contact.
    con = st["contact"]
    floor = osim.ContactHalfSpace(
        osim.Vec3(0, con["ground_level_m"], 0),
        osim.Vec3(0, 0, -math.pi / 2),
        model.getGround(),
        "floor",
    )
    model.addContactGeometry(floor)
    bodies = model.getBodySet()
    for s in con["spheres"]:
        loc = s["location_m"]
        sph = osim.ContactSphere(
            s["radius_m"], osim.Vec3(loc[0], loc[1], loc[2]), bodies.get(s["body"]), s["name"]
        )
        model.addContactGeometry(sph)
        ssf = osim.SmoothSphereHalfSpaceForce("force_" + s["name"], sph, floor)
        ssf.set_stiffness(s["stiffness_pa"])
        ssf.set_dissipation(con["dissipation_s_per_m"])
        ssf.set_static_friction(con["static_friction"])
        ssf.set_dynamic_friction(con["dynamic_friction"])
        ssf.set_viscous_friction(con["viscous_friction"])
        ssf.set_transition_velocity(con["transition_velocity_m_per_s"])
        ssf.set_constant_contact_force(con["constant_contact_force"])
        ssf.set_hertz_smoothing(con["hertz_smoothing"])
        ssf.set_hunt_crossley_smoothing(con["hunt_crossley_smoothing"])
        model.addForce(ssf)
    model.finalizeConnections()
    state = model.initSystem()
    return model, state


def check(case):
    """Generalised-force check at the frames' reference states: OpenSim's
    accelerations with and without the spheres, turned into foot-coordinate
    forces with the mass matrix. Prints one JSON line with, per foot
    coordinate, the RMS over frames of (OpenSim spheres - podokin contact)
    and of everything else OpenSim does differently ("other": zero when
    controllers, ligaments and the prescribed shank agree; the limit forces'
    mismatch, CoordinateLimitForce's softer first 0.01 rad, shows here)."""
    with open(os.path.join(case, "stance.json")) as f:
        st = json.load(f)
    model, state = build(case, st)
    names = st["coordinates"]
    cs = model.getCoordinateSet()
    nq = len(names)
    # Mobility index of each coordinate (as opensim_dynamics.py).
    tree = [None] * nq
    for n in names:
        for m in names:
            cs.get(m).setSpeedValue(state, 0.0)
        cs.get(n).setSpeedValue(state, 1.0)
        uvec = state.getU()
        hits = [i for i in range(uvec.size()) if uvec.get(i) == 1.0]
        tree[hits[0]] = n
    spheres = [model.getForceSet().get("force_" + s["name"]) for s in st["contact"]["spheres"]]
    fr, dense = st["frames"], st["dense"]
    m = (len(dense["t"]) - 1) // (len(fr["t"]) - 1)
    matter = model.getMatterSubsystem()
    foot = [names.index(n) for n in st["foot"]]
    sq_c = [0.0] * len(foot)
    sq_o = [0.0] * len(foot)
    peak_c = [0.0] * len(foot)
    for k in range(len(fr["t"])):
        state.setTime(fr["t"][k])
        for n, q, u in zip(names, fr["q_ref"][k], fr["qd_ref"][k]):
            cs.get(n).setValue(state, float(q), False)
            cs.get(n).setSpeedValue(state, float(u))
        qdd_ref = dense["qdd_ref"][k * m]
        acc = {}
        for on in (True, False):
            for f in spheres:
                f.setAppliesForce(state, on)
            model.realizeAcceleration(state)
            acc[on] = [cs.get(n).getAccelerationValue(state) for n in names]
        for f in spheres:
            f.setAppliesForce(state, True)
        model.realizePosition(state)
        M = osim.Matrix()
        matter.calcM(state, M)

        def mult(v):
            out = [0.0] * nq
            for a in range(nq):
                out[names.index(tree[a])] = sum(
                    M.get(a, b) * v[names.index(tree[b])] for b in range(nq)
                )
            return out

        q_sph = mult([acc[True][i] - acc[False][i] for i in range(nq)])
        other = mult([acc[False][i] - qdd_ref[i] for i in range(nq)])
        for j, i in enumerate(foot):
            pod = fr["contact_generalized_force_foot"][k][j]
            d = q_sph[i] - pod
            sq_c[j] += d * d
            if os.environ.get("PODOKIN_OSIM_VERBOSE") == "1":
                print("frame %d %s: spheres %.3f podokin %.3f N m" % (k, st["foot"][j], q_sph[i], pod), file=sys.stderr)
            peak_c[j] = max(peak_c[j], abs(pod))
            o = other[i] + pod - fr["limit_generalized_force_foot"][k][j]
            sq_o[j] += o * o
    nf = len(fr["t"])
    print(
        json.dumps(
            {
                "contact_rms_n_m": {n: math.sqrt(sq_c[j] / nf) for j, n in enumerate(st["foot"])},
                "podokin_contact_peak_n_m": {n: peak_c[j] for j, n in enumerate(st["foot"])},
                "other_rms_n_m": {n: math.sqrt(sq_o[j] / nf) for j, n in enumerate(st["foot"])},
            }
        )
    )


def main(case, end_time=None):
    with open(os.path.join(case, "stance.json")) as f:
        st = json.load(f)
    t0 = time.perf_counter()
    model, state = build(case, st)
    names = st["coordinates"]
    cs = model.getCoordinateSet()
    fr = st["frames"]
    q0, u0 = fr["q_ref"][0], fr["qd_ref"][0]
    for n, q, u in zip(names, q0, u0):
        c = cs.get(n)
        c.setValue(state, float(q), False)
        c.setSpeedValue(state, float(u))
    state.setTime(0.0)
    model.realizeVelocity(state)
    integ = st["integrator"]
    manager = osim.Manager(model)
    method = getattr(osim.Manager, "IntegratorMethod_" + integ["method"])
    manager.setIntegratorMethod(method)
    manager.setIntegratorAccuracy(integ["accuracy"])
    manager.initialize(state)
    init_s = time.perf_counter() - t0
    end = float(end_time) if end_time is not None else st["end_time_s"]
    times = [t for t in fr["t"] if t <= end + 1e-12]
    traj = [[0.0] + [cs.get(n).getValue(state) for n in names]]
    t1 = time.perf_counter()
    for t in times[1:]:
        state = manager.integrate(t)
        traj.append([t] + [cs.get(n).getValue(state) for n in names])
    run_s = time.perf_counter() - t1
    # The Manager records the state after every integrator step (the
    # Python binding does not expose SimTK::Integrator::getNumStepsTaken).
    steps = None
    try:
        steps = manager.getStatesTable().getNumRows() - 1
    except Exception as e:
        print("steps unavailable: %s" % e, file=sys.stderr)
    with open(os.path.join(case, "opensim_q.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time"] + names)
        for r in traj:
            w.writerow(["%.17g" % x for x in r])
    rms = {}
    for n in st["foot"]:
        i = names.index(n)
        sq = [(row[1 + i] - fr["q_ref"][k][i]) ** 2 for k, row in enumerate(traj)]
        rms[n] = math.degrees(math.sqrt(sum(sq) / len(sq)))
    print(
        json.dumps(
            {
                "opensim_stance_s": run_s,
                "init_s": init_s,
                "steps": steps,
                "frames": len(traj),
                "end_time_s": times[-1],
                "rms_vs_reference_deg": rms,
                "accuracy": integ["accuracy"],
                "integrator": integ["method"],
            }
        )
    )


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        raise SystemExit(__doc__)
    if len(sys.argv) == 3 and sys.argv[2] == "check":
        check(sys.argv[1])
    else:
        main(sys.argv[1], sys.argv[2] if len(sys.argv) == 3 else None)

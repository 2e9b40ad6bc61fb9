#!/usr/bin/env python
"""An independent family of synthetic foot trials for podokin (issue 16 item 2).

podokin's own generator (src/synth) shares the estimator's assumptions, so
accuracy measured on its trials rests on an inverse crime. This generator
shares no code and no assumption with src/synth, src/contact or
src/estimator (none of them was read while writing it). It poses podokin's
exported OpenSim model (``podokin model export --out foot.osim``) with
OpenSim 4.6 and makes everything else itself:

* its own sole per subject, attached to the bodies and defined in their
  frames, never derived from pressure: one rotated ellipsoid per loaded
  body, or a union of 20-60 small spheres, or a smooth thickness map; the
  pads' lowest points at the model's neutral pose are deliberately not on
  one plane;
* its own tissue law (p = k d or p = k d^1.5), sampled on 3 x 3 points per
  sensor cell and averaged;
* walking kinematics written from published barefoot patterns, a vertical
  force that follows a double-humped GRF, a centre of pressure that rolls
  from heel to hallux, and a foot that does not slide on the plate;
* skin markers placed 2-5 mm off the model's positions per subject, with
  smooth skin-motion artefact and jitter; pressure with gain noise,
  threshold and quantisation.

Usage:
  python generate.py --model foot.osim --out DIR --subjects 1,2 --trials 10

writes DIR/subject_<S>/{subject.json, static/, walk_01/, ...}; each trial
directory holds pressure.apd, markers.trc, truth.mot, metadata.json,
truth.json (and ik_all.mot for walks: OpenSim IK with all 16 markers).
Seeds: 1-6 for choosing/tuning, 101-110 held out for the docs' tables,
201-203 for CI (docs/independent-trials.md). Nobody tunes on 101-110.

Sources of the walking patterns (values paraphrased and rounded, not copied
curves):
  Leardini A, Benedetti MG, Berti L, Bettinelli D, Nativo R, Giannini S
    (2007) Rear-foot, mid-foot and fore-foot motion during the stance phase
    of gait. Gait Posture 25:453-462 (tibio-calcaneal, midfoot and
    metatarsophalangeal ranges over stance).
  Jenkyn TR, Nicol AC (2007) A multi-segment kinematic model of the foot
    with a novel definition of forefoot motion for use in clinical gait
    analysis during walking. J Biomech 40:3271-3278 (hindfoot
    eversion/inversion, forefoot twist of a few degrees).
  Lundgren P, Nester C, Liu A, et al. (2008) Invasive in vivo measurement
    of rear-, mid- and forefoot motion during walking. Gait Posture
    28:93-100 (bone-pin ranges: midtarsal and tarsometatarsal motion of
    3-10 deg, the 5th ray more mobile than the 1st).
  Perry J, Burnfield JM (2010) Gait Analysis: Normal and Pathological
    Function, 2nd ed. (ankle rockers, phases, heel off near 50 % stance).
  Winter DA (1991) The Biomechanics and Motor Control of Human Gait, 2nd
    ed. (vertical GRF double hump of ~1.1-1.2 body weights, ankle about
    5 deg plantarflexion at loading, ~10 deg dorsiflexion late in stance,
    ~15 deg plantarflexion at toe off).
"""
import argparse
import json
import math
import os
import sys
import time

# one BLAS thread: the arrays are small, and threads fight on a busy machine
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np
from numpy.random import Generator, PCG64
from scipy.interpolate import PchipInterpolator, CubicSpline
from scipy.optimize import brentq

import opensim as osim

SHANK = ["shank_tilt", "shank_list", "shank_rotation", "shank_tx", "shank_ty", "shank_tz"]
FOOT = ["ankle_angle", "subtalar_angle", "midtarsal_ap", "midtarsal_oblique",
        "tmt_ray1", "tmt_ray5", "mtp_flexion", "mtp_abduction"]
COORDS = SHANK + FOOT
BODIES = ["shank", "talus", "calcaneus", "midfoot", "forefoot", "toes"]
REGIONS = ["calcaneus", "midfoot", "forefoot", "toes"]  # region name = body name
MARKERS = ["LM", "CCrD", "CCaD", "Cu", "Na", "CM", "BMTII", "CMTII", "CMTI", "CMTV",
           "LDFI", "DFI", "EPILB", "CrDOB", "CaVOB", "CaDOB"]
G = 9.80665

# Plate (docs/conventions.md "Plate", default pose): 64 x 64 cells, rows along
# lab x with pitch 7.62 mm, columns along lab z with pitch 5.08 mm, cell
# (0, 0)'s outer corner at the lab origin, surface at y = 0.
ROWS, COLS = 64, 64
ROW_PITCH, COL_PITCH = 7.62e-3, 5.08e-3
SUB = 3  # sample points per cell along each axis (3 x 3, averaged)

# Pressure sensor model (our choice, footscan-like): gain noise, additive
# noise, threshold, quantisation and saturation in N/cm^2.
GAIN_SD = 0.03
NOISE_PA = 300.0
THRESHOLD_NCM2 = 0.27
QUANT_NCM2 = 0.05
SATURATE_NCM2 = 127.0

PRESSURE_HZ = 500.0
MARKER_HZ = 200.0


# ---------------------------------------------------------------- rotations
def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rot_vec(v):
    """Rotation matrix of a rotation vector (axis * angle)."""
    th = np.linalg.norm(v)
    if th < 1e-15:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def log_rot(R):
    """Rotation vector of a rotation matrix (small and moderate angles)."""
    c = (np.trace(R) - 1) / 2
    th = math.acos(max(-1.0, min(1.0, c)))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-12:
        return w / 2
    return w * th / (2 * math.sin(th))


def decompose_zxy(R):
    """Angles (a, b, c) with R = Rz(a) Rx(b) Ry(c): the shank joint's
    body-fixed z, x, y rotation sequence (checked against OpenSim in
    FootModel.check_shank_decomposition)."""
    b = math.asin(max(-1.0, min(1.0, R[2, 1])))
    a = math.atan2(-R[0, 1], R[1, 1])
    c = math.atan2(-R[2, 0], R[2, 2])
    return a, b, c


def random_unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


# ------------------------------------------------------------------- model
class FootModel:
    """podokin's exported model, posed with OpenSim 4.6."""

    def __init__(self, path):
        osim.Logger.setLevelString("error")
        self.path = os.path.abspath(path)
        self.model = osim.Model(self.path)
        self.state = self.model.initSystem()
        cs = self.model.getCoordinateSet()
        self.coord = {}
        for i in range(cs.getSize()):
            c = cs.get(i)
            self.coord[c.getName()] = c
        missing = [n for n in COORDS if n not in self.coord]
        if missing:
            raise SystemExit(f"model {path}: missing coordinates {missing}")
        self.ranges = {n: (self.coord[n].getRangeMin(), self.coord[n].getRangeMax()) for n in COORDS}
        bs = self.model.getBodySet()
        self.body = {n: bs.get(n) for n in BODIES}
        ms = self.model.getMarkerSet()
        self.marker_body = {}
        self.marker_loc = {}
        for i in range(ms.getSize()):
            m = ms.get(i)
            name = m.getName()
            if name not in MARKERS:
                continue
            body = m.getParentFrameName().split("/")[-1]
            loc = m.get_location()
            self.marker_body[name] = body
            self.marker_loc[name] = np.array([loc.get(0), loc.get(1), loc.get(2)])
        missing = [n for n in MARKERS if n not in self.marker_body]
        if missing:
            raise SystemExit(f"model {path}: missing markers {missing}")
        zero = self.fk({})
        self.shank_origin0 = zero["shank"][1].copy()
        self.neutral = zero

    def fk(self, q):
        """Body transforms in ground, {body: (R 3x3, p 3)}, for the
        coordinates in q (radians / metres; missing ones are 0)."""
        for n in COORDS:
            self.coord[n].setValue(self.state, float(q.get(n, 0.0)), False)
        self.model.realizePosition(self.state)
        out = {}
        for n, b in self.body.items():
            T = b.getTransformInGround(self.state)
            R = T.R().asMat33()
            p = T.p()
            out[n] = (np.array([[R.get(i, j) for j in range(3)] for i in range(3)]),
                      np.array([p.get(0), p.get(1), p.get(2)]))
        return out

    def markers_opensim(self, q):
        """Marker positions (model placement) from OpenSim itself."""
        for n in COORDS:
            self.coord[n].setValue(self.state, float(q.get(n, 0.0)), False)
        self.model.realizePosition(self.state)
        ms = self.model.getMarkerSet()
        out = {}
        for name in MARKERS:
            p = ms.get(name).getLocationInGround(self.state)
            out[name] = np.array([p.get(0), p.get(1), p.get(2)])
        return out

    def shank_coords(self, RG, S):
        """Shank coordinates that put the whole model through the rigid map
        x -> RG x + S applied to its pose at shank coordinates 0."""
        a, b, c = decompose_zxy(RG)
        t = RG @ self.shank_origin0 + S - self.shank_origin0
        return {"shank_tilt": a, "shank_list": b, "shank_rotation": c,
                "shank_tx": t[0], "shank_ty": t[1], "shank_tz": t[2]}

    def check_shank_decomposition(self, rng):
        """OpenSim's own marker positions at the decomposed coordinates must
        equal the rigid map of the shank-zero pose (guards the sequence)."""
        qf = {n: rng.uniform(-0.1, 0.1) for n in FOOT}
        T0 = self.fk(qf)
        RG = rz(0.3) @ rx(-0.1) @ ry(0.25)
        S = np.array([0.05, -0.02, 0.11])
        q = dict(qf)
        q.update(self.shank_coords(RG, S))
        mk = self.markers_opensim(q)
        err = 0.0
        for name in MARKERS:
            R, p = T0[self.marker_body[name]]
            mine = RG @ (R @ self.marker_loc[name] + p) + S
            err = max(err, float(np.linalg.norm(mine - mk[name])))
        if err > 1e-9:
            raise SystemExit(f"shank decomposition disagrees with OpenSim by {err} m")

    def anatomical_signs(self):
        """Sign per foot coordinate such that sign * q is the anatomical
        motion our patterns are written in (right foot, lab frame x forward,
        y up, z right): ankle plantarflexion, subtalar eversion, midtarsal_ap
        eversion, midtarsal_oblique dorsiflexion, 1st/5th ray dorsiflexion,
        MTP dorsiflexion (extension), MTP abduction. Read from the model's
        own axes by turning each coordinate by +0.1 rad."""
        parent = {"ankle_angle": "shank", "subtalar_angle": "talus",
                  "midtarsal_ap": "calcaneus", "midtarsal_oblique": "calcaneus",
                  "tmt_ray1": "midfoot", "tmt_ray5": "midfoot",
                  "mtp_flexion": "forefoot", "mtp_abduction": "forefoot"}
        child = {"ankle_angle": "talus", "subtalar_angle": "calcaneus",
                 "midtarsal_ap": "midfoot", "midtarsal_oblique": "midfoot",
                 "tmt_ray1": "forefoot", "tmt_ray5": "forefoot",
                 "mtp_flexion": "toes", "mtp_abduction": "toes"}
        # anatomical direction as a rotation vector in the (lab-parallel)
        # parent frame, right foot: +z is toes up (dorsiflexion), +x turns
        # the sole to face medially (inversion), +y turns the toes medially
        # (adduction).
        want = {"ankle_angle": np.array([0, 0, -1.0]),       # plantarflexion
                "subtalar_angle": np.array([-1.0, 0, 0]),    # eversion
                "midtarsal_ap": np.array([-1.0, 0, 0]),      # eversion
                "midtarsal_oblique": np.array([0, 0, 1.0]),  # dorsiflexion
                "tmt_ray1": np.array([0, 0, 1.0]),           # dorsiflexion
                "tmt_ray5": np.array([0, 0, 1.0]),           # dorsiflexion
                "mtp_flexion": np.array([0, 0, 1.0]),        # dorsiflexion
                "mtp_abduction": np.array([0, -1.0, 0])}     # abduction
        signs, axes = {}, {}
        base = self.fk({})
        for n in FOOT:
            T = self.fk({n: 0.1})
            Rp = T[parent[n]][0]
            Rc = T[child[n]][0]
            Rp0, Rc0 = base[parent[n]][0], base[child[n]][0]
            rel = (Rp.T @ Rc) @ (Rp0.T @ Rc0).T
            w = log_rot(rel) / 0.1
            axes[n] = w.tolist()
            d = float(w @ want[n])
            if abs(d) < 0.2:
                raise SystemExit(f"{n}: its axis {w} has no clear anatomical direction")
            signs[n] = 1.0 if d > 0 else -1.0
        return signs, axes


# -------------------------------------------------------------- landmarks
def landmarks(fm):
    """Foot landmarks at the model's neutral pose (lab, m), from the model's
    bone-fixed marker positions: where the heel, the metatarsal heads and
    the hallux are. The plantar surface of the neutral model is at y = 0
    (the lab frame's standing pose, docs/conventions.md)."""
    mk = {}
    for name in MARKERS:
        R, p = fm.neutral[fm.marker_body[name]]
        mk[name] = R @ fm.marker_loc[name] + p
    heel_back = min(mk["CCrD"][0], mk["CCaD"][0])
    calc_z = 0.5 * (mk["CCrD"][2] + mk["CCaD"][2])
    mt1, mt5 = mk["CMTI"], mk["CMTV"]
    hallux = mk["DFI"]
    lat_z = max(mt5[2], mk["Cu"][2])
    return {"markers": mk, "heel_back_x": heel_back, "calc_z": calc_z,
            "mt1": mt1, "mt5": mt5, "hallux": hallux, "cu": mk["Cu"], "lat_z": lat_z}


# ------------------------------------------------------------------ subject
def draw_subject(sid, fm):
    """Every per-subject parameter, drawn from PCG64(seed = subject id)."""
    rng = Generator(PCG64(int(sid)))
    s = {"id": int(sid), "seed": int(sid), "side": "R"}
    s["body_mass_kg"] = float(rng.uniform(55.0, 95.0))
    s["foot_type"] = str(rng.choice(["normal", "normal", "flat"]))
    s["offsets_deg"] = {n: float(rng.choice([-1.0, 1.0]) * rng.uniform(2.0, 6.0)) for n in FOOT}
    s["toe_out_deg"] = float(rng.uniform(-10.0, 10.0))
    s["standing_roll_deg"] = float(rng.uniform(-1.5, 1.5))
    off = {}
    for name in MARKERS:
        off[name] = (random_unit(rng) * rng.uniform(2e-3, 5e-3)).tolist()
    s["marker_offsets_m"] = off
    # sole kind and tissue law cycle with the id, so that any 6 consecutive
    # ids hold all six combinations (the tuning, held-out and CI sets each
    # see every kind)
    s["sole_kind"] = ["ellipsoids", "spheres", "heightfield"][int(sid) % 3]
    s["tissue_law"] = ["linear", "power1.5"][(int(sid) // 3) % 2]
    # linear-law stiffness: log-uniform 4e7-1e8 Pa/m (plantar tissue,
    # E ~ 0.4-1 MPa over a ~10 mm layer); peak pressures of 400-500 kPa then
    # compress the sole by ~4-12 mm, within a heel pad's thickness
    s["k_linear_pa_per_m"] = float(math.exp(rng.uniform(math.log(4e7), math.log(1e8))))
    s["k_region_scale"] = {r: float(rng.uniform(0.7, 1.3)) for r in REGIONS}
    s["d_ref_m"] = 4e-3  # power law scaled to give the linear law's pressure at 4 mm
    # lowest points of the pads at neutral, above the plane y = 0 (m); the
    # heel pad is the reference at 0; the others are several mm off it.
    flat = s["foot_type"] == "flat"
    fore = float(rng.choice([-1.0, 1.0]) * rng.uniform(2e-3, 6e-3))
    s["pad_lowest_y_m"] = {
        "calcaneus": 0.0,
        "forefoot": fore,
        "toes": fore + float(rng.uniform(2e-3, 6e-3)),
        # the lateral midfoot band touches in most feet (arch index 0.21-0.26
        # is normal: Cavanagh & Rodgers 1987), lightly unless the foot is
        # flat; drawn as its height above the line joining the heel and
        # forefoot pads' lowest points (made absolute in draw_sole)
        "midfoot": float(rng.uniform(-1.5e-3, 0.5e-3) if flat else rng.uniform(0.5e-3, 2.5e-3)),
    }
    s["midfoot_above_heel_forefoot_line_m"] = s["pad_lowest_y_m"]["midfoot"]
    s["plate_heel_x_m"] = float(rng.uniform(0.07, 0.11))
    s["plate_heel_z_m"] = float(rng.uniform(0.12, 0.17))
    s["sole"] = draw_sole(rng, s, fm)
    return s, rng


def draw_sole(rng, s, fm):
    """The subject's sole, defined at the neutral pose (lab) and stored in
    the body frames. Kind (a) ellipsoids, (b) spheres, (c) height field."""
    L = landmarks(fm)
    flat = s["foot_type"] == "flat"
    mt1, mt5, hal = L["mt1"], L["mt5"], L["hallux"]
    mt_mid = 0.5 * (mt1 + mt5)
    mt_dir = (mt1 - mt5)[[0, 2]]
    heel_x = L["heel_back_x"]
    # Region footprints (centre x, z, half-length along x, half-width along
    # z, in-plane yaw): our own anatomy-based layout from the model markers.
    reg = {
        "calcaneus": dict(cx=heel_x + rng.uniform(0.026, 0.034), cz=L["calc_z"] + rng.uniform(-0.004, 0.004),
                          ax=rng.uniform(0.030, 0.040), az=rng.uniform(0.022, 0.029), yaw=rng.uniform(-0.15, 0.15),
                          ay=rng.uniform(0.016, 0.024)),
        "midfoot": dict(cx=0.5 * (heel_x + 0.035 + mt5[0]) + rng.uniform(-0.005, 0.005),
                        cz=L["lat_z"] - (rng.uniform(0.022, 0.030) if flat else rng.uniform(0.012, 0.018)),
                        ax=rng.uniform(0.032, 0.045), az=(rng.uniform(0.020, 0.030) if flat else rng.uniform(0.011, 0.017)),
                        yaw=rng.uniform(-0.15, 0.15), ay=rng.uniform(0.008, 0.014)),
        "forefoot": dict(cx=mt_mid[0] - rng.uniform(0.0, 0.006), cz=mt_mid[2] + rng.uniform(-0.004, 0.004),
                         ax=rng.uniform(0.020, 0.027), az=0.5 * np.linalg.norm(mt_dir) + rng.uniform(0.008, 0.014),
                         yaw=0.0,
                         ay=rng.uniform(0.012, 0.020)),
        "toes": dict(cx=hal[0] - rng.uniform(0.002, 0.008), cz=hal[2] + rng.uniform(-0.003, 0.003),
                     ax=rng.uniform(0.015, 0.021), az=rng.uniform(0.011, 0.015), yaw=rng.uniform(-0.15, 0.15),
                     ay=rng.uniform(0.008, 0.012)),
    }
    # the forefoot pad lies across the metatarsal heads: its z half-axis
    # follows the MT1-MT5 line (yaw = that line's angle off lab z)
    line = mt5 - mt1
    reg["forefoot"]["yaw"] = float(math.atan2(line[0], line[2]) + rng.uniform(-0.08, 0.08))
    for r in reg.values():
        for k in list(r):
            r[k] = float(r[k])
    low = s["pad_lowest_y_m"]
    f = (reg["midfoot"]["cx"] - reg["calcaneus"]["cx"]) / (reg["forefoot"]["cx"] - reg["calcaneus"]["cx"])
    low["midfoot"] = float(low["calcaneus"] + f * (low["forefoot"] - low["calcaneus"])
                           + s["midfoot_above_heel_forefoot_line_m"])
    sole = {"kind": s["sole_kind"], "regions": reg, "pads": []}
    kind = s["sole_kind"]
    if kind == "ellipsoids":
        for name in REGIONS:
            r = reg[name]
            ang = math.radians(rng.uniform(5.0, 25.0))
            Rt = rot_vec(random_unit(rng) * ang) @ ry(r["yaw"])
            sole["pads"].append({"body": name, "type": "ellipsoid", "semi_axes_m": [r["ax"], r["ay"], r["az"]],
                                 "rotation_lab": Rt.tolist(), "tilt_deg": math.degrees(ang),
                                 "lowest_y_m": s["pad_lowest_y_m"][name], "centre_xz_m": [r["cx"], r["cz"]]})
    elif kind == "spheres":
        n = int(rng.integers(20, 61))
        share = {"calcaneus": 0.3, "midfoot": 0.15, "forefoot": 0.35, "toes": 0.2}
        counts = {k: max(2, int(round(v * n))) for k, v in share.items()}
        for name in REGIONS:
            r = reg[name]
            for _ in range(counts[name]):
                rad = rng.uniform(0.005, 0.015)
                # a point inside the region's footprint (uniform in the ellipse)
                rr, th = math.sqrt(rng.uniform()) * 0.85, rng.uniform(0, 2 * math.pi)
                u, v = rr * math.cos(th) * r["ax"], rr * math.sin(th) * r["az"]
                cy, sy = math.cos(r["yaw"]), math.sin(r["yaw"])
                x = r["cx"] + cy * u + sy * v
                z = r["cz"] - sy * u + cy * v
                # the region's surface rises towards its rim (a rounded pad)
                rise = 1.5e-3 if name == "midfoot" else 4e-3  # the band is flatter than the pads
                low = s["pad_lowest_y_m"][name] + rise * rr ** 2 + rng.uniform(0.0, 1.5e-3)
                sole["pads"].append({"body": name, "type": "sphere", "radius_m": rad,
                                     "lowest": [x, low, z]})
    else:
        for name in REGIONS:
            r = reg[name]
            bumps = [(rng.uniform(20, 80), rng.uniform(20, 80), rng.uniform(0, 2 * math.pi),
                      rng.uniform(0.3e-3, 1.0e-3)) for _ in range(3)]
            sole["pads"].append({"body": name, "type": "heightfield", "bowl_rise_m": float(rng.uniform(6e-3, 12e-3)),
                                 "bumps": bumps, "lowest_y_m": s["pad_lowest_y_m"][name]})
    return sole


def sole_points(sole, fm, spacing=0.75e-3):
    """The sole as body-fixed surface points {body: N x 3 (body frame)}:
    every kind is sampled as its lower surface over a body-frame grid."""
    pts = {b: [] for b in REGIONS}
    reg = sole["regions"]

    def to_body(body, P):
        R, p = fm.neutral[body]
        return (P - p) @ R  # R^T (P - p) row-wise

    def grid_for(r, margin=1.15):
        ext = margin * max(r["ax"], r["az"])
        xs = np.arange(r["cx"] - ext, r["cx"] + ext, spacing)
        zs = np.arange(r["cz"] - ext, r["cz"] + ext, spacing)
        X, Z = np.meshgrid(xs, zs, indexing="ij")
        return X.ravel(), Z.ravel()

    if sole["kind"] == "ellipsoids":
        for pad in sole["pads"]:
            r = reg[pad["body"]]
            a = np.array(pad["semi_axes_m"])
            R = np.array(pad["rotation_lab"])
            A = R @ np.diag(1 / a ** 2) @ R.T
            Ai = np.linalg.inv(A)
            u = np.array([0.0, 1.0, 0.0])
            # centre so that the lowest point is at the drawn height
            low = np.array([r["cx"], pad["lowest_y_m"], r["cz"]])
            c = low + Ai @ u / math.sqrt(u @ Ai @ u)
            X, Z = grid_for(r, margin=1.25)
            d = np.stack([X - c[0], np.zeros_like(X), Z - c[2]], axis=1)
            a2 = A[1, 1]
            b = 2 * (d @ A[:, 1])
            c0 = np.einsum("ij,jk,ik->i", d, A, d) - 1
            disc = b * b - 4 * a2 * c0
            ok = disc > 0
            ylow = (-b[ok] - np.sqrt(disc[ok])) / (2 * a2) + c[1]
            P = np.stack([X[ok], ylow, Z[ok]], axis=1)
            pad["centre_lab_neutral_m"] = c.tolist()
            pts[pad["body"]].append(to_body(pad["body"], P))
    elif sole["kind"] == "spheres":
        for name in REGIONS:
            sph = [p for p in sole["pads"] if p["body"] == name]
            r = reg[name]
            X, Z = grid_for(r, margin=1.3)
            Y = np.full(X.shape, np.inf)
            for p in sph:
                cx, low, cz = p["lowest"]
                rad = p["radius_m"]
                q = rad ** 2 - (X - cx) ** 2 - (Z - cz) ** 2
                m = q > 0
                y = low + rad - np.sqrt(np.where(m, q, 0.0))
                Y = np.where(m, np.minimum(Y, y), Y)
            ok = np.isfinite(Y)
            pts[name].append(to_body(name, np.stack([X[ok], Y[ok], Z[ok]], axis=1)))
    else:
        for pad in sole["pads"]:
            r = reg[pad["body"]]
            X, Z = grid_for(r, margin=1.0)
            cy, sy = math.cos(r["yaw"]), math.sin(r["yaw"])
            u = (cy * (X - r["cx"]) - sy * (Z - r["cz"])) / r["ax"]
            v = (sy * (X - r["cx"]) + cy * (Z - r["cz"])) / r["az"]
            rho2 = u * u + v * v
            m = rho2 <= 1.0
            # thickness map: lowest at the region's centre, rising as a bowl
            # towards the rim, plus smooth bumps of up to ~1 mm
            Y = pad["lowest_y_m"] + pad["bowl_rise_m"] * rho2 ** 1.5
            for kx, kz, ph, amp in pad["bumps"]:
                Y = Y + amp * (1 + np.cos(kx * (X - r["cx"]) + kz * (Z - r["cz"]) + ph)) / 2
            pts[pad["body"]].append(to_body(pad["body"], np.stack([X[m], Y[m], Z[m]], axis=1)))
    return {b: (np.concatenate(v) if v else np.zeros((0, 3))) for b, v in pts.items()}


# ------------------------------------------------------------------ contact
class Contact:
    """The subject's sole against the plate: per-sample-point penetration
    below y = 0, tissue law per region, averaged over 3 x 3 points per cell."""

    def __init__(self, subject, fm):
        self.fm = fm
        pts = sole_points(subject["sole"], fm)
        self.bodies = [b for b in REGIONS if len(pts[b])]
        self.body_pts = [pts[b] for b in self.bodies]
        self.n_pts = sum(len(p) for p in self.body_pts)
        self.region_of_pt = np.concatenate([np.full(len(pts[b]), i) for i, b in enumerate(self.bodies)])
        self.all_pts = np.concatenate(self.body_pts)
        self.nx, self.nz = ROWS * SUB, COLS * SUB
        self.bx, self.bz = ROW_PITCH / SUB, COL_PITCH / SUB
        self.bin_area = self.bx * self.bz
        k = subject["k_linear_pa_per_m"]
        self.n_exp = 1.0 if subject["tissue_law"] == "linear" else 1.5
        kk = k if self.n_exp == 1.0 else k / math.sqrt(subject["d_ref_m"])
        self.k_region = np.array([kk * subject["k_region_scale"][b] for b in self.bodies])
        self.k_pt = self.k_region[self.region_of_pt]
        # body-fixed reference points for the roll-over fraction: the heel
        # pad's centre (0) and the metatarsal heads' midpoint (1)
        L = landmarks(fm)
        reg = subject["sole"]["regions"]
        self.heel_ref = ("calcaneus", self._to_body("calcaneus", np.array([reg["calcaneus"]["cx"], 0.0, reg["calcaneus"]["cz"]])))
        mtm = 0.5 * (L["mt1"] + L["mt5"])
        self.mt_ref = ("forefoot", self._to_body("forefoot", np.array([mtm[0], 0.0, mtm[2]])))
        bxc = (np.arange(self.nx) + 0.5) * self.bx
        bzc = (np.arange(self.nz) + 0.5) * self.bz
        self.bin_x = np.repeat(bxc, self.nz)
        self.bin_z = np.tile(bzc, self.nx)

    def _to_body(self, body, P):
        R, p = self.fm.neutral[body]
        return R.T @ (P - p)

    def points_lab0(self, T0, idx=None):
        """Sole points in the lab at shank coordinates 0 (N x 3), or only
        the points idx (in the concatenated order)."""
        if idx is None:
            return np.concatenate([P @ T0[b][0].T + T0[b][1] for b, P in zip(self.bodies, self.body_pts)])
        out = np.empty((len(idx), 3))
        reg = self.region_of_pt[idx]
        for i, b in enumerate(self.bodies):
            m = reg == i
            if m.any():
                out[m] = self.all_pts[idx[m]] @ T0[b][0].T + T0[b][1]
        return out

    def refs_lab0(self, T0):
        out = []
        for b, p in (self.heel_ref, self.mt_ref):
            R, o = T0[b]
            out.append(R @ p + o)
        return out

    def bins(self, P):
        """Lowest sole height per sample bin (inf where no sole), and the
        point that attains it (-1)."""
        ix = np.floor(P[:, 0] / self.bx).astype(np.int64)
        iz = np.floor(P[:, 2] / self.bz).astype(np.int64)
        ok = (ix >= 0) & (ix < self.nx) & (iz >= 0) & (iz < self.nz)
        if not ok.all():
            # points off the plate may be in the air (swing margins), never
            # near the contact
            if (P[~ok, 1] < 0.005).any():
                raise RuntimeError("the sole's contact left the plate; place the foot further inside")
            keep = np.nonzero(ok)[0]
            P, ix, iz = P[ok], ix[ok], iz[ok]
        else:
            keep = None
        flat = ix * self.nz + iz
        y = np.full(self.nx * self.nz, np.inf)
        np.minimum.at(y, flat, P[:, 1])
        # which point is lowest per bin: the one whose height equals the min
        is_low = P[:, 1] == y[flat]
        owner = np.full(self.nx * self.nz, -1, dtype=np.int64)
        low = np.nonzero(is_low)[0]
        owner[flat[is_low]] = low if keep is None else keep[low]
        return y, owner

    def solve_dy(self, y, owner, force):
        """Vertical shift dy (m, + up) of the whole foot such that the sole's
        plate force equals `force` (N). Returns dy and per-bin pressure."""
        m = np.isfinite(y)
        yb = y[m]
        kb = self.k_pt[owner[m]]
        n = self.n_exp
        A = self.bin_area

        def F(dy):
            d = np.maximum(0.0, -(yb + dy))
            return A * float(np.sum(kb * d ** n))

        top = -float(yb.min())
        if force <= 0:
            dy = top + 1e-3
        else:
            lo = top - 0.05
            while F(lo) < force:
                lo -= 0.05
            dy = brentq(lambda v: F(v) - force, lo, top, xtol=1e-9)
        p = np.zeros_like(y)
        d = np.maximum(0.0, -(yb + dy))
        p[m] = kb * d ** n
        return dy, p

    def cop(self, p):
        idx = np.flatnonzero(p)
        if len(idx) == 0:
            return None
        f = p[idx]
        tot = f.sum()
        return np.array([np.dot(f, self.bin_x[idx]) / tot, np.dot(f, self.bin_z[idx]) / tot])

    def cells(self, p):
        """Per-cell pressure (Pa): mean over the cell's 3 x 3 sample bins."""
        return p.reshape(ROWS, SUB, COLS, SUB).mean(axis=(1, 3))

    def region_force(self, p, owner):
        m = np.flatnonzero(p)
        out = np.bincount(self.region_of_pt[owner[m]], weights=p[m] * self.bin_area, minlength=len(self.bodies))
        return {b: float(out[i]) for i, b in enumerate(self.bodies)}


# ----------------------------------------------------------------- patterns
# Walking patterns over stance (fraction s in 0..1), in anatomical degrees
# (signs: FootModel.anatomical_signs). Keyframes are ours, written from the
# sources in the module docstring; they are smoothed by PCHIP.
PATTERN = {
    # tibia-talus: a few deg plantarflexion at loading, ~10 deg
    # dorsiflexion at ~75-80 % stance, ~12 deg plantarflexion at toe off
    # (Winter 1991; Perry & Burnfield 2010; Leardini 2007 tibio-calcaneal).
    "ankle_angle": [(0, 2), (0.08, 5), (0.3, -2), (0.6, -8), (0.78, -10), (0.9, -1), (1.0, 12)],
    # subtalar: eversion through loading and midstance, inversion in
    # push-off; ~10 deg range (Leardini 2007; Jenkyn & Nicol 2007).
    "subtalar_angle": [(0, -3), (0.12, 2), (0.3, 4), (0.55, 2), (0.8, -3), (1.0, -6)],
    # midtarsal, longitudinal axis: forefoot eversion in midstance,
    # inversion in push-off (Lundgren 2008: a few deg).
    "midtarsal_ap": [(0, 0), (0.3, 2), (0.6, 1), (0.9, -3), (1.0, -3)],
    # midtarsal, oblique axis: arch flattens (dorsiflexion ~4 deg) under
    # load, plantarflexes in push-off (windlass) (Leardini 2007 midfoot).
    "midtarsal_oblique": [(0, 0), (0.15, 1), (0.45, 4), (0.7, 1), (0.9, -5), (1.0, -4)],
    # tarsometatarsal rays: small dorsiflexion under load, plantarflexion
    # late; the 5th ray more mobile than the 1st (Lundgren 2008).
    "tmt_ray1": [(0, 0), (0.4, 2.5), (0.65, 2), (0.9, -2), (1.0, -2)],
    "tmt_ray5": [(0, 0), (0.4, 3.5), (0.65, 2), (0.9, -3.5), (1.0, -3.5)],
    # MTP: toes extended at heel strike, near neutral in foot flat,
    # dorsiflexion to ~40 deg at ~90 % stance (Leardini 2007 hallux).
    "mtp_flexion": [(0, 12), (0.12, 3), (0.45, 5), (0.65, 14), (0.85, 34), (0.93, 40), (1.0, 35)],
    "mtp_abduction": [(0, 0), (0.5, 1), (0.9, 3), (1.0, 3)],
}
# roll-over, first half: the centre of pressure's place between the heel
# pad centre (0) and the metatarsal heads (1) (our reading of the common
# description: heel until ~12 %, fast through the midfoot, forefoot from
# ~40 %); second half (from heel off): the toes' share of the load on
# forefoot + toes, rising towards toe off as the hallux takes over. The
# foot's pitch is corrected frame by frame to follow these aims (a soft
# aim: the sole's shape decides what is reachable).
COP_TARGET = [(0, -0.15), (0.12, 0.05), (0.2, 0.25), (0.3, 0.5), (0.4, 0.7), (0.5, 0.82),
              (0.6, 0.9), (1.0, 1.1)]
TOE_SHARE_TARGET = [(0, 0.0), (0.55, 0.02), (0.7, 0.1), (0.85, 0.2), (0.95, 0.35), (1.0, 0.5)]
# foot pitch (calcaneus about lab z, + toes up): ~17 deg at heel strike,
# flat from ~14 % (Perry & Burnfield 2010 rockers); from heel off it is set
# by the toes staying on the plate (below) and the roll-over.
PITCH_HS_DEG = 17.0


def pchip(keys):
    s = np.array([k[0] for k in keys])
    v = np.array([k[1] for k in keys])
    return PchipInterpolator(s, v, extrapolate=True)


def smoothstep(x, a, b):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def grf_shape(rng):
    """Vertical GRF / body weight over stance: A sin(pi s) + B sin(3 pi s) +
    C sin(2 pi s) through the drawn first peak (s = 0.23), valley (0.5) and
    second peak (0.77)."""
    p1 = rng.uniform(1.08, 1.22)
    p2 = rng.uniform(1.05, 1.20)
    val = rng.uniform(0.70, 0.85)
    S = np.array([0.23, 0.5, 0.77])
    M = np.stack([np.sin(np.pi * S), np.sin(3 * np.pi * S), np.sin(2 * np.pi * S)], axis=1)
    A, B, C = np.linalg.solve(M, [p1, val, p2])
    return (lambda s: A * np.sin(np.pi * s) + B * np.sin(3 * np.pi * s) + C * np.sin(2 * np.pi * s)), \
        {"peak1_bw": p1, "valley_bw": val, "peak2_bw": p2, "coef": [A, B, C]}


# -------------------------------------------------------------- simulation
def foot_q(subject, signs, s, trial_var):
    """Foot coordinates (rad) at stance fractions s (array) for a trial."""
    out = {}
    for n in FOOT:
        base = pchip(PATTERN[n])
        v = trial_var[n]
        sw = np.clip(s + v["warp"] * np.sin(np.pi * np.clip(s, 0, 1)), 0, 1)
        deg = base(sw) * v["scale"] + v["const"] + v["bump"] * np.sin(np.pi * sw * v["bump_k"] + v["bump_ph"])
        out[n] = np.radians(signs[n] * deg + subject["offsets_deg"][n])
    return out


def draw_trial_var(rng):
    return {n: {"const": rng.normal(0, 1.0), "scale": rng.normal(1.0, 0.1), "bump": rng.normal(0, 0.8),
                "bump_k": rng.uniform(1.0, 2.5), "bump_ph": rng.uniform(0, 2 * np.pi),
                "warp": rng.normal(0, 0.02)} for n in FOOT}


def pose_RG(T0, pitch, roll, toe_out):
    """Whole-model rotation that gives the calcaneus the global orientation
    Ry(-toe_out) Rz(pitch) Rx(roll) relative to its neutral (right foot:
    toe-out turns the toes to +z)."""
    Rcal = ry(-toe_out) @ rz(pitch) @ rx(roll)
    return Rcal @ T0["calcaneus"][0].T


def simulate(fm, subject, contact, kind, rng):
    """One trial: returns dict with pressure frames, marker frames, truth q."""
    bw = subject["body_mass_kg"] * G
    signs = subject["_signs"]
    if kind == "walk":
        T = float(rng.uniform(0.60, 0.75))
        grf, grf_info = grf_shape(rng)
        tv = draw_trial_var(rng)
        toe_out = math.radians(subject["toe_out_deg"] + rng.normal(0, 1.5))
        roll0 = math.radians(subject["standing_roll_deg"] + rng.normal(0, 1.0))
        pitch_hs = math.radians(PITCH_HS_DEG + rng.normal(0, 2.0))
        cop_shift = rng.normal(0, 0.03)
        toe_scale = rng.normal(0, 0.15)
    else:
        T = float(rng.uniform(1.5, 2.0))
        grf_info = {"mean_bw": 0.5}
        toe_out = math.radians(subject["toe_out_deg"])
        roll0 = math.radians(subject["standing_roll_deg"])
        sway = {"f": rng.uniform(0.2, 0.7, size=4), "ph": rng.uniform(0, 2 * np.pi, size=4),
                "ankle_deg": rng.uniform(0.3, 0.7), "sub_deg": rng.uniform(0.1, 0.4),
                "cop": rng.uniform(0.02, 0.05), "force": rng.uniform(0.01, 0.03)}
        cop0 = rng.uniform(0.33, 0.45)
    n_p = int(round(T * PRESSURE_HZ)) + 1
    tp = np.arange(n_p) / PRESSURE_HZ
    T = tp[-1]
    s = tp / T
    # foot coordinates and targets at the pressure frames
    if kind == "walk":
        qf = foot_q(subject, signs, s, tv)
        # a floor of 0.5 N keeps the first and last frames touching (no
        # jump of the vertical translation); it is below the plate threshold
        force = np.maximum(bw * grf(s), 0.5)
        cop_t = pchip(COP_TARGET)(s) + cop_shift * np.sin(np.pi * s)
        toe_t = np.clip(pchip(TOE_SHARE_TARGET)(s) * (1 + toe_scale), 0, 0.9)
        beta = smoothstep(s, 0.50, 0.65)
        w = smoothstep(s, 0.06, 0.16) * 0.97
    else:
        qf = {n: np.full(n_p, math.radians(subject["offsets_deg"][n])) for n in FOOT}
        qf["ankle_angle"] = qf["ankle_angle"] + math.radians(sway["ankle_deg"]) * np.sin(2 * np.pi * sway["f"][0] * tp + sway["ph"][0])
        qf["subtalar_angle"] = qf["subtalar_angle"] + math.radians(sway["sub_deg"]) * np.sin(2 * np.pi * sway["f"][1] * tp + sway["ph"][1])
        force = 0.5 * bw * (1 + sway["force"] * np.sin(2 * np.pi * sway["f"][2] * tp + sway["ph"][2]))
        cop_t = cop0 + sway["cop"] * np.sin(2 * np.pi * sway["f"][3] * tp + sway["ph"][3])
        w = np.full(n_p, 0.97)
        toe_t = np.zeros(n_p)
        beta = np.zeros(n_p)
    T0s = [fm.fk({n: qf[n][k] for n in FOOT}) for k in range(n_p)]
    _p0 = {}

    def P0(k):
        """Sole points at shank coordinates 0 for frame k (last few cached)."""
        if k not in _p0:
            if len(_p0) > 3:
                _p0.pop(next(iter(_p0)))
            _p0[k] = contact.points_lab0(T0s[k])
        return _p0[k]

    refs = [contact.refs_lab0(T0) for T0 in T0s]
    # prescribed pitch: heel strike -> flat; late stance: the toes stay flat
    if kind == "walk":
        stand = fm.fk({n: math.radians(subject["offsets_deg"][n]) for n in FOOT})
        Rt_stand = stand["calcaneus"][0].T @ stand["toes"][0]
        toes_rel = np.array([log_rot((T0["calcaneus"][0].T @ T0["toes"][0]) @ Rt_stand.T)[2] for T0 in T0s])
        presc = pitch_hs * (1 - smoothstep(s, 0.0, 0.14)) - toes_rel * smoothstep(s, 0.40, 0.60)
    else:
        presc = np.zeros(n_p)
    roll = np.full(n_p, roll0)

    # placement: the heel pad's centre at the drawn plate spot at frame 0
    RG0 = pose_RG(T0s[0], presc[0], roll0, toe_out)
    h0 = RG0 @ refs[0][0]
    S = np.array([subject["plate_heel_x_m"] - h0[0], 0.0, subject["plate_heel_z_m"] - h0[2]])
    if kind == "walk":
        # at heel strike the heel pad's centre is ahead of the contact; put
        # the first contact near the drawn spot
        S[0] += 0.02

    def evaluate(k, pitch, Sh):
        RG = pose_RG(T0s[k], pitch, roll[k], toe_out)
        P = P0(k) @ RG.T + Sh
        y, owner = contact.bins(P)
        dy, p = contact.solve_dy(y, owner, force[k])
        return RG, P, y, owner, dy, p

    def frac(RG, Sh, p):
        c = contact.cop(p)
        if c is None:
            return None
        h = RG @ refs_k[0] + Sh
        m = RG @ refs_k[1] + Sh
        d = (m - h)[[0, 2]]
        return float(np.dot(c - h[[0, 2]], d) / np.dot(d, d))

    # 1) pitch correction delta on a coarse grid (every 5th pressure frame):
    #    e(delta) = w (target - fraction) + (1 - w) c delta, increasing in delta
    coarse = list(range(0, n_p, 5))
    if coarse[-1] != n_p - 1:
        coarse.append(n_p - 1)
    deltas = []
    lim = math.radians(15.0)
    prev = 0.0
    for k in coarse:
        refs_k = refs[k]
        if force[k] <= 0 or w[k] <= 0:
            deltas.append(0.0 if w[k] <= 0 else prev)
            continue

        def e(dl):
            RG, P, y, owner, dy, p = evaluate(k, presc[k] + dl, S)
            f = frac(RG, S, p)
            aim = (1 - beta[k]) * (cop_t[k] - f)
            if beta[k] > 0:
                rf = contact.region_force(p, owner)
                ft = rf.get("toes", 0.0)
                share = ft / max(ft + rf.get("forefoot", 0.0), 1e-9)
                aim += beta[k] * (toe_t[k] - share)
            return w[k] * aim + (1 - w[k]) * 2.0 * dl + 0.02 * dl

        lo, hi = max(-lim, prev - math.radians(4)), min(lim, prev + math.radians(4))
        elo, ehi = e(lo), e(hi)
        if elo > 0 and lo > -lim:
            lo, elo = -lim, e(-lim)
        if ehi < 0 and hi < lim:
            hi, ehi = lim, e(lim)
        if elo > 0:
            dl = lo
        elif ehi < 0:
            dl = hi
        else:
            dl = brentq(e, lo, hi, xtol=math.radians(0.01))
        deltas.append(dl)
        prev = dl
    delta = CubicSpline(tp[coarse], deltas)(tp)
    pitch = presc + delta

    # 2) sequential pass at the pressure rate: vertical force balance, and
    #    no slip: the force-weighted horizontal motion of the loaded sole
    #    points between frames is cancelled by the horizontal translation
    frames = np.zeros((n_p, ROWS, COLS))
    Sx = np.zeros((n_p, 3))
    dys = np.zeros(n_p)
    regions = []
    cops = []
    max_pen = 0.0
    for k in range(n_p):
        refs_k = refs[k]
        RG, P, y, owner, dy, p = evaluate(k, pitch[k], S)
        frames[k] = contact.cells(p)
        Sx[k] = S
        dys[k] = dy
        fin = np.isfinite(y)
        if fin.any():
            max_pen = max(max_pen, float(-(y[fin] + dy).min()))
        regions.append(contact.region_force(p, owner))
        c = contact.cop(p)
        cops.append(None if c is None else frac(RG, S, p))
        if k + 1 < n_p:
            m = (owner >= 0) & (p > 0)
            if m.any():
                idx = owner[m]
                wts = p[m]
                RGn = pose_RG(T0s[k + 1], pitch[k + 1], roll[k + 1], toe_out)
                Pn = contact.points_lab0(T0s[k + 1], idx) @ RGn.T + S
                disp = Pn - P[idx]
                mv = (disp * wts[:, None]).sum(axis=0) / wts.sum()
                S = S - np.array([mv[0], 0.0, mv[2]])
    # rigid-map parameters per pressure frame: RG (via pitch/roll/toe-out and
    # T0) and translation S + dy
    trans = Sx + np.stack([np.zeros(n_p), dys, np.zeros(n_p)], axis=1)
    # recording clock: a swing margin before heel strike and after toe off
    # (walks), on multiples of 10 ms so both rates keep their grids; in the
    # margins the foot holds its first / last stance pose and moves away at
    # a swing velocity (earlier: behind and above; later: ahead and above)
    if kind == "walk":
        t_pre = 0.01 * int(rng.integers(5, 16))
        t_post = 0.01 * int(rng.integers(5, 16))
        v_pre = np.array([rng.uniform(0.2, 0.5), -rng.uniform(0.1, 0.25), 0.0])
        v_post = np.array([rng.uniform(0.3, 0.6), rng.uniform(0.15, 0.3), 0.0])
    else:
        t_pre = t_post = 0.0
        v_pre = v_post = np.zeros(3)
    total = t_pre + T + t_post
    n_pr = int(round(total * PRESSURE_HZ)) + 1
    n_pre = int(round(t_pre * PRESSURE_HZ))
    tpr = np.arange(n_pr) / PRESSURE_HZ
    rec = np.zeros((n_pr, ROWS, COLS))
    rec[n_pre:n_pre + n_p] = frames
    for k in list(range(n_pre)) + list(range(n_pre + n_p, n_pr)):
        tau = tpr[k] - t_pre
        j = 0 if tau < 0 else n_p - 1
        tr = trans[j] + (v_pre * tau if tau < 0 else v_post * (tau - T))
        RG = pose_RG(T0s[j], pitch[j], roll[j], toe_out)
        y, owner = contact.bins(P0(j) @ RG.T + tr)
        m = np.isfinite(y)
        p = np.zeros_like(y)
        p[m] = contact.k_pt[owner[m]] * np.maximum(0.0, -y[m]) ** contact.n_exp
        rec[k] = contact.cells(p)
    frames = rec

    # marker frames on the same clock
    n_m = int(math.floor(total * MARKER_HZ + 1e-9)) + 1
    tm = np.arange(n_m) / MARKER_HZ
    tau_m = tm - t_pre
    sm = np.clip(tau_m, 0.0, T) / T
    if kind == "walk":
        qfm = foot_q(subject, signs, sm, tv)
    else:
        qfm = {n: np.full(n_m, math.radians(subject["offsets_deg"][n])) for n in FOOT}
        qfm["ankle_angle"] = qfm["ankle_angle"] + math.radians(sway["ankle_deg"]) * np.sin(2 * np.pi * sway["f"][0] * tm + sway["ph"][0])
        qfm["subtalar_angle"] = qfm["subtalar_angle"] + math.radians(sway["sub_deg"]) * np.sin(2 * np.pi * sway["f"][1] * tm + sway["ph"][1])
    tc = np.clip(tau_m, 0.0, T)
    pitch_m = CubicSpline(tp, pitch)(tc)
    trans_m = CubicSpline(tp, trans, axis=0)(tc)
    trans_m = trans_m + np.where(tau_m[:, None] < 0, v_pre[None, :] * tau_m[:, None], 0.0) \
        + np.where(tau_m[:, None] > T, v_post[None, :] * (tau_m - T)[:, None], 0.0)
    truth = np.zeros((n_m, len(COORDS)))
    marker_true = np.zeros((n_m, len(MARKERS), 3))
    moff = {n: np.array(subject["marker_offsets_m"][n]) for n in MARKERS}
    if subject.get("_ideal_markers"):
        moff = {n: np.zeros(3) for n in MARKERS}
    for j in range(n_m):
        qd = {n: qfm[n][j] for n in FOOT}
        T0 = fm.fk(qd)
        RG = pose_RG(T0, pitch_m[j], roll0, toe_out)
        q = dict(qd)
        q.update(fm.shank_coords(RG, trans_m[j]))
        truth[j] = [q[n] for n in COORDS]
        for i, name in enumerate(MARKERS):
            R, o = T0[fm.marker_body[name]]
            marker_true[j, i] = RG @ (R @ (fm.marker_loc[name] + moff[name]) + o) + trans_m[j]
    # skin-motion artefact: per marker, a sum of 3 low-frequency sinusoids
    # per axis, scaled to a peak magnitude of 2-4 mm (walks; 0.5 mm static),
    # plus 0.3 mm white jitter
    art = np.zeros_like(marker_true)
    art_info = {}
    for i, name in enumerate(MARKERS):
        a = np.zeros((n_m, 3))
        for ax in range(3):
            for _ in range(3):
                f = rng.uniform(0.5, 3.0)
                a[:, ax] += rng.normal() * np.sin(2 * np.pi * f * tm + rng.uniform(0, 2 * np.pi))
        peak = rng.uniform(2e-3, 4e-3) if kind == "walk" else 0.5e-3
        mag = np.linalg.norm(a, axis=1).max()
        a *= peak / mag
        art[:, i] = a
        art_info[name] = peak
    markers = marker_true + art + rng.normal(0, 0.3e-3, size=marker_true.shape)
    if subject.get("_ideal_markers"):
        markers = marker_true

    # pressure sensor model
    clean = frames.copy()
    meas = clean * (1 + GAIN_SD * rng.normal(size=clean.shape)) + NOISE_PA * rng.normal(size=clean.shape) * (clean > 0)
    ncm2 = meas / 1e4
    ncm2 = np.where(ncm2 < THRESHOLD_NCM2, 0.0, ncm2)
    ncm2 = np.minimum(np.round(ncm2 / QUANT_NCM2) * QUANT_NCM2, SATURATE_NCM2)

    out = {"T": T, "t_pre": t_pre, "t_post": t_post, "tp": tp, "tpr": tpr, "tm": tm, "pressure_ncm2": ncm2, "clean_pa": clean,
           "force_target": force, "truth": truth, "markers": markers, "regions": regions,
           "cop_frac": cops, "cop_target": cop_t, "toe_share_target": toe_t, "pitch_deg": np.degrees(pitch),
           "grf": grf_info, "artefact_peak_m": art_info, "toe_out_deg": math.degrees(toe_out),
           "roll_deg": math.degrees(roll0), "delta_deg": np.degrees(delta), "max_penetration_m": max_pen}
    if kind == "walk":
        out["trial_variation_deg"] = tv
        out["_grf_rng"] = Generator(PCG64(rng.integers(2 ** 63)))
        out["_bw"] = bw
        out["_shear_ap"] = float(rng.uniform(0.15, 0.22))
        out["_shear_ml"] = float(rng.uniform(0.02, 0.06))
        out["grf"]["shear_ap_peak_bw"] = out["_shear_ap"]
        out["grf"]["shear_medial_peak_bw"] = out["_shear_ml"]
    return out


# ------------------------------------------------------------------ writers
def write_apd(path, ncm2, dt_s, side):
    """footscan 'CadCam' APD with frames, the layout podokin's reader
    documents (src/formats/apd.rs) and `podokin synth` writes: CRLF lines,
    N/cm2, mm, ms, MinIdx=1, [Data] = the peak image, then [Data1]..."""
    n = ncm2.shape[0]
    peak = ncm2.max(axis=0)
    lines = ["[General]", "Description=footscan CadCam export (podokin independent generator)",
             "UnitDistance=mm", "UnitPressure=N/cm2", "UnitTime=ms", "MinIdx=1", f"MaxIdx={n}",
             f"TimeDiff={dt_s * 1000:g}", f"FootSide={side}", "",
             "[Technical]", f"MaxSensorsX={ROWS}", f"MaxSensorsY={COLS}", "StartSensX=0", "StartSensY=0",
             f"SensCountX={ROWS}", f"SensCountY={COLS}",
             f"LDistX={ROW_PITCH * 1000:g}", f"LDistY={COL_PITCH * 1000:g}", ""]

    # values are multiples of the quantum: print them from a lookup table
    steps = np.rint(ncm2 / QUANT_NCM2).astype(np.int64)
    lut = np.array(["0"] + [f"{i * QUANT_NCM2:.2f}".rstrip("0").rstrip(".") for i in range(1, int(steps.max()) + 2)],
                   dtype=object)
    pk = np.rint(peak / QUANT_NCM2).astype(np.int64)

    def block(a):
        return ["\t".join(row) for row in lut[a].tolist()]

    lines.append("[Data]")
    lines += block(pk)
    for k in range(n):
        lines.append(f"[Data{k + 1}]")
        lines += block(steps[k])
    with open(path, "w", newline="") as f:
        f.write("\r\n".join(lines) + "\r\n")


def write_grf(path, res):
    """grf.mot as `podokin synth` writes it (1000 Hz, one plate `ground_`,
    force, point, torque columns, N and m). Vertical force and centre of
    pressure come from the sole's clean pressure (plus 1 N plate noise);
    the shear is a published-shape placeholder (braking then propulsion,
    peak 0.15-0.22 BW; small medial force; Winter 1991), not a result of
    this generator's contact, which is vertical only."""
    rng = res["_grf_rng"]
    tpr, clean = res["tpr"], res["clean_pa"]
    area = ROW_PITCH * COL_PITCH
    F = clean.sum(axis=(1, 2)) * area
    xc = (np.arange(ROWS) + 0.5) * ROW_PITCH
    zc = (np.arange(COLS) + 0.5) * COL_PITCH
    with np.errstate(invalid="ignore", divide="ignore"):
        px = np.where(F > 0, (clean.sum(axis=2) @ xc) * area / F, 0.0)
        pz = np.where(F > 0, (clean.sum(axis=1) @ zc) * area / F, 0.0)
    t = np.round(np.arange(int(round(tpr[-1] * 1000)) + 1) / 1000.0, 6)
    Fv = np.interp(t, tpr, F)
    on = Fv > 0
    Pxi = np.interp(t, tpr, px)
    Pzi = np.interp(t, tpr, pz)
    s = np.clip((t - res["t_pre"]) / res["T"], 0, 1)
    bw = res["_bw"]
    ap = -res["_shear_ap"] * bw * np.sin(2 * np.pi * s) * on
    ml = -res["_shear_ml"] * bw * np.sin(np.pi * s) * on
    if res.get("mirrored"):
        ml = -ml  # medial is -z for a right foot, +z for a left one
    Fv = np.where(on, Fv + rng.normal(0, 1.0, size=Fv.shape), 0.0)
    cols = ["ground_force_vx", "ground_force_vy", "ground_force_vz", "ground_force_px", "ground_force_py",
            "ground_force_pz", "ground_torque_x", "ground_torque_y", "ground_torque_z"]
    out = ["synthetic_grf", "version=1", f"nRows={len(t)}", f"nColumns={len(cols) + 1}", "inDegrees=no",
           "endheader", "time\t" + "\t".join(cols)]
    for k in range(len(t)):
        row = [ap[k], Fv[k], ml[k], Pxi[k] if on[k] else 0.0, 0.0, Pzi[k] if on[k] else 0.0, 0.0, 0.0, 0.0]
        out.append(f"{t[k]:g}\t" + "\t".join(f"{v:.10g}" for v in row))
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def write_trc(path, times, names, xyz_m, rate):
    n = len(names)
    out = ["PathFileType\t4\t(X/Y/Z)\tpodokin.trc",
           "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
           f"{rate:g}\t{rate:g}\t{len(times)}\t{n}\tmm\t{rate:g}\t1\t{len(times)}",
           "Frame#\tTime" + "".join(f"\t{m}\t\t" for m in names),
           "\t" + "".join(f"\tX{i}\tY{i}\tZ{i}" for i in range(1, n + 1)),
           ""]
    for k, t in enumerate(times):
        row = f"{k + 1}\t{t:.6f}" + "".join(f"\t{v * 1000:.4f}" for v in xyz_m[k].ravel()) + "\t"
        out.append(row)
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def write_mot(path, name, times, cols, data):
    out = [name, "version=1", f"nRows={len(times)}", f"nColumns={len(cols) + 1}", "inDegrees=yes", "endheader",
           "time\t" + "\t".join(cols)]
    for t, row in zip(times, data):
        out.append(f"{t:.6f}\t" + "\t".join(f"{v:.8g}" for v in row))
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def truth_degrees(truth):
    d = truth.copy()
    for i, n in enumerate(COORDS):
        if n not in ("shank_tx", "shank_ty", "shank_tz"):
            d[:, i] = np.degrees(d[:, i])
    return d


# -------------------------------------------------------------- left feet
PLATE_WIDTH = COLS * COL_PITCH


def mirror_osim(src, dst):
    """The left foot's model from the right one's .osim, as docs/conventions.md
    "Left feet" describes it: the lab mirror z -> -z; rotation axes a become
    -M a (M = diag(1, 1, -1)) so every coordinate keeps its anatomical
    meaning; translation axes become M t except the ground joint's (lab
    axes); offsets, markers, centres of mass and path points get z -> -z;
    offset orientations (body-fixed x-y-z angles a, b, c) become -a, -b, c."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(src)
    root = tree.getroot()

    def vec(el):
        return [float(v) for v in el.text.split()]

    def put(el, v):
        el.text = " ".join(repr(float(x)) for x in v)

    for m in root.iter("Model"):
        m.set("name", m.get("name", "").replace("right", "left"))
    for b in root.iter("Body"):
        mc = b.find("mass_center")
        if mc is not None:
            v = vec(mc)
            put(mc, [v[0], v[1], -v[2]])
        ine = b.find("inertia")
        if ine is not None:
            v = vec(ine)
            put(ine, [v[0], v[1], v[2], v[3], -v[4], -v[5]])
    for f in root.iter("PhysicalOffsetFrame"):
        t = f.find("translation")
        if t is not None:
            v = vec(t)
            put(t, [v[0], v[1], -v[2]])
        o = f.find("orientation")
        if o is not None:
            v = vec(o)
            put(o, [-v[0], -v[1], v[2]])
    for j in root.iter("CustomJoint"):
        parent = j.find("frames/PhysicalOffsetFrame/socket_parent")
        ground = parent is not None and parent.text.strip() == "/ground"
        for ax in j.iter("TransformAxis"):
            a = ax.find("axis")
            v = vec(a)
            if ax.get("name", "").startswith("rotation"):
                put(a, [-v[0], -v[1], v[2]])
            elif not ground:
                put(a, [v[0], v[1], -v[2]])
    for tag in ("Marker", "PathPoint"):
        for m in root.iter(tag):
            loc = m.find("location")
            if loc is not None:
                v = vec(loc)
                put(loc, [v[0], v[1], -v[2]])
    tree.write(dst, xml_declaration=True, encoding="UTF-8")


def mirror_result(res):
    """A right-foot trial as the same subject's left foot on the same plate:
    lab z -> PLATE_WIDTH - z, so plate column c becomes column 63 - c; the
    coordinates keep their values except shank_tz (the mirrored model's
    ground translations stay lab axes)."""
    res["pressure_ncm2"] = res["pressure_ncm2"][:, :, ::-1].copy()
    res["clean_pa"] = res["clean_pa"][:, :, ::-1].copy()
    res["markers"] = res["markers"].copy()
    res["markers"][..., 2] = PLATE_WIDTH - res["markers"][..., 2]
    tz = COORDS.index("shank_tz")
    res["truth"] = res["truth"].copy()
    res["truth"][:, tz] = PLATE_WIDTH - res["truth"][:, tz]
    res["mirrored"] = True
    return res


# ----------------------------------------------------------------------- IK
def run_ik(model_path, trial_dir):
    """OpenSim InverseKinematicsTool, all 16 markers weight 1 (the approach
    of tests/python/opensim_ik.py), writes ik_all.mot."""
    model = osim.Model(model_path)
    model.initSystem()
    tasks = osim.IKTaskSet()
    for name in MARKERS:
        t = osim.IKMarkerTask()
        t.setName(name)
        t.setApply(True)
        t.setWeight(1.0)
        tasks.cloneAndAppend(t)
    trc = os.path.join(trial_dir, "markers.trc")
    table = osim.TimeSeriesTableVec3(trc)
    times = list(table.getIndependentColumn())
    tool = osim.InverseKinematicsTool()
    tool.setModel(model)
    tool.setMarkerDataFileName(trc)
    tool.set_IKTaskSet(tasks)
    tool.setStartTime(times[0])
    tool.setEndTime(times[-1])
    tool.setOutputMotionFileName(os.path.join(trial_dir, "ik_all.mot"))
    tool.set_report_marker_locations(False)
    tool.set_report_errors(False)
    tool.setResultsDir(trial_dir)
    # the tool prints a model summary on the C++ stdout: keep ours clean
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            tool.run()
    finally:
        os.dup2(saved, 1)
        os.close(saved)


# --------------------------------------------------------------------- main
def jsonable(o):
    if isinstance(o, dict):
        return {k: jsonable(v) for k, v in o.items() if not k.startswith("_")}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    return o


def write_trial(fm, subject, tdir, kind, res, args):
    os.makedirs(tdir, exist_ok=True)
    write_apd(os.path.join(tdir, "pressure.apd"), res["pressure_ncm2"], 1 / PRESSURE_HZ, subject["side"])
    if kind == "walk":
        write_grf(os.path.join(tdir, "grf.mot"), res)
    write_trc(os.path.join(tdir, "markers.trc"), res["tm"], MARKERS, res["markers"], MARKER_HZ)
    write_mot(os.path.join(tdir, "truth.mot"), "truth", res["tm"], COORDS, truth_degrees(res["truth"]))
    meta = {"side": subject["side"], "condition": "barefoot", "marker_set": "mo" if kind == "static" else "pige",
            "kind": "static" if kind == "static" else "walking", "pressure_start_s": 0.0,
            "plate_pose": {"origin": [0.0, 0.0, 0.0], "row_axis": [1.0, 0.0, 0.0], "col_axis": [0.0, 0.0, 1.0]}}
    with open(os.path.join(tdir, "metadata.json"), "w") as f:
        json.dump(meta, f, indent=1)
    # summary of the trial's truth for the accuracy code and the report
    F = np.array([sum(r.values()) for r in res["regions"]])
    regions = {b: np.array([r.get(b, 0.0) for r in res["regions"]]) for b in REGIONS}
    bw = subject["body_mass_kg"] * G
    info = {"generator": "tests/python/indep/generate.py", "subject": subject["id"], "kind": kind,
            "side": subject["side"], "body_mass_kg": subject["body_mass_kg"],
            "stance_start_s": float(res["t_pre"]), "stance_end_s": float(res["t_pre"] + res["T"]),
            "peak_force_n": float(F.max()), "body_weight_n": float(bw),
            "files": ["pressure.apd", "markers.trc", "truth.mot", "metadata.json", "truth.json"]
            + (["grf.mot"] if kind == "walk" else [])
            + (["ik_all.mot"] if kind == "walk" and not args.no_ik else []),
            "pressure_hz": PRESSURE_HZ, "marker_hz": MARKER_HZ,
            "coordinates": COORDS, "grf": res["grf"], "toe_out_deg": res["toe_out_deg"],
            "roll_deg": res["roll_deg"],
            "peak_force_bw": float(F.max() / bw), "max_penetration_m": res["max_penetration_m"],
            "region_peak_force_bw": {b: float(v.max() / bw) for b, v in regions.items()},
            "artefact_peak_m": res["artefact_peak_m"],
            "pitch_deg_min_max": [float(res["pitch_deg"].min()), float(res["pitch_deg"].max())],
            "pitch_correction_deg_min_max": [float(res["delta_deg"].min()), float(res["delta_deg"].max())]}
    if "trial_variation_deg" in res:
        info["trial_variation_deg"] = res["trial_variation_deg"]
    with open(os.path.join(tdir, "truth.json"), "w") as f:
        json.dump(jsonable(info), f, indent=1)
    np.savez_compressed(os.path.join(tdir, "generator_series.npz"), t=res["tp"] + res["t_pre"], force_target=res["force_target"],
                        force=F, **{f"force_{b}": v for b, v in regions.items()},
                        cop_frac=np.array([np.nan if c is None else c for c in res["cop_frac"]]),
                        cop_target=res["cop_target"], toe_share_target=res["toe_share_target"], pitch_deg=res["pitch_deg"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help="podokin's exported model (podokin model export --out foot.osim)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--subjects", required=True, help="comma-separated subject ids (= seeds)")
    ap.add_argument("--trials", type=int, default=10, help="walking trials per subject")
    ap.add_argument("--side", default="R", choices=["R", "L"],
                    help="R (default), or L: the same subjects' trials mirrored (z -> -z) as left feet")
    ap.add_argument("--no-ik", action="store_true", help="skip OpenSim IK (ik_all.mot)")
    ap.add_argument("--ideal-markers", action="store_true",
                    help="check only: markers at the model's positions, no artefact, no jitter "
                         "(OpenSim IK must then recover truth.mot)")
    args = ap.parse_args(argv)
    fm = FootModel(args.model)
    fm.check_shank_decomposition(Generator(PCG64(0)))
    signs, axes = fm.anatomical_signs()
    for sid in [int(x) for x in args.subjects.split(",") if x.strip()]:
        t0 = time.perf_counter()
        subject, rng = draw_subject(sid, fm)
        subject["_signs"] = signs
        subject["_ideal_markers"] = args.ideal_markers
        subject["side"] = args.side
        subject["ideal_markers"] = bool(args.ideal_markers)
        contact = Contact(subject, fm)
        sdir = os.path.join(args.out, f"subject_{sid}")
        os.makedirs(sdir, exist_ok=True)
        ik_model = fm.path
        if args.side == "L":
            ik_model = os.path.join(sdir, "model_left.osim")
            mirror_osim(fm.path, ik_model)
        res = simulate(fm, subject, contact, "static", rng)
        if args.side == "L":
            res = mirror_result(res)
        write_trial(fm, subject, os.path.join(sdir, "static"), "static", res, args)
        for k in range(1, args.trials + 1):
            res = simulate(fm, subject, contact, "walk", rng)
            if args.side == "L":
                res = mirror_result(res)
            tdir = os.path.join(sdir, f"walk_{k:02d}")
            write_trial(fm, subject, tdir, "walk", res, args)
            if not args.no_ik:
                run_ik(ik_model, tdir)
        rec = dict(subject)
        rec["anatomical_signs"] = signs
        rec["coordinate_axes_in_parent"] = axes
        rec["sole_point_count"] = contact.n_pts
        rec["generator"] = "tests/python/indep/generate.py"
        rec["model"] = os.path.basename(fm.path)
        rec["walking_trials"] = args.trials
        rec["seconds"] = time.perf_counter() - t0
        with open(os.path.join(sdir, "subject.json"), "w") as f:
            json.dump(jsonable(rec), f, indent=1)
        print(f"subject {sid}: static + {args.trials} walks in {rec['seconds']:.1f} s -> {sdir}", file=sys.stderr)


if __name__ == "__main__":
    main()

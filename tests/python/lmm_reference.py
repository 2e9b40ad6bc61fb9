#!/usr/bin/env python3
"""statsmodels MixedLM reference for podokin's linear mixed model.

Usage:
  lmm_reference.py fit DATA.csv "y ~ 1 + A + B + (1 | G)" reml|ml
      Prints JSON: term names, fe_params, cov_re (random-intercept
      variance), scale (residual variance), llf, converged, and the
      fitlme-style SE sqrt(diag((X' V^-1 X)^-1)) computed in numpy with
      statsmodels' fitted variances (V = scale I + cov_re Z Z').
  lmm_reference.py batch < JOBS.json
      The same for a JSON list of {"path", "formula", "method"}; prints a
      JSON list of results in order.
  lmm_reference.py generate DIR
      Writes the fixture CSVs (deterministic: numpy default_rng with fixed
      seeds) into DIR.

The formula family is podokin's: one "(1 | G)" term, the rest patsy terms.
statsmodels is run with a tight gradient tolerance so that its optimiser
error (default ~1e-4 in the variance components) does not dominate the
comparison.
"""
import json
import os
import re
import sys
import warnings

import numpy as np


RANDOM_TERM = re.compile(r"\+?\s*\(\s*1\s*\|\s*([A-Za-z_][A-Za-z0-9_.]*)\s*\)\s*\+?")


def split_formula(formula):
    match = RANDOM_TERM.search(formula)
    if match is None:
        raise SystemExit("formula has no (1 | G) term")
    group = match.group(1)
    fixed = (formula[: match.start()] + " + " + formula[match.end():]).strip()
    fixed = re.sub(r"\+\s*\+", "+", fixed)
    fixed = re.sub(r"\+\s*$", "", fixed.strip())
    fixed = re.sub(r"~\s*\+", "~", fixed)
    return fixed, group


def fit(path, formula, method):
    print(json.dumps(fit_result(path, formula, method)))


def batch():
    """Reads a JSON list of {path, formula, method} from stdin, prints a
    JSON list of results (one process: statsmodels imported once)."""
    jobs = json.load(sys.stdin)
    print(json.dumps([fit_result(j["path"], j["formula"], j["method"]) for j in jobs]))


def fit_result(path, formula, method):
    import pandas as pd
    import statsmodels.formula.api as smf

    data = pd.read_csv(path)
    fixed, group = split_formula(formula)
    data[group] = data[group].astype(str)
    model = smf.mixedlm(fixed, data, groups=data[group])
    reml = method.lower() == "reml"
    best = None
    # Several optimisers, keep the best criterion: the reference must be the
    # optimum, not wherever one optimiser stopped.
    for opt in (["bfgs"], ["lbfgs"], ["nm", "bfgs"]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                result = model.fit(reml=reml, method=opt, gtol=1e-12, maxiter=5000)
            except Exception:  # noqa: BLE001 - try the next optimiser
                continue
        finite = np.isfinite(result.llf) and np.all(np.isfinite(result.fe_params)) \
            and np.isfinite(result.scale) and np.all(np.isfinite(np.asarray(result.cov_re)))
        # Some optimisers stop at a singular point with llf = inf: not a fit.
        if finite and (best is None or result.llf > best.llf):
            best = result
    if best is None:
        raise SystemExit("no statsmodels optimiser produced a finite fit")
    result = best
    scale = float(result.scale)
    cov_re = float(np.asarray(result.cov_re).reshape(-1)[0])
    x = model.exog
    groups = np.asarray(model.groups)
    xtvx = np.zeros((x.shape[1], x.shape[1]))
    for g in np.unique(groups):
        xg = x[groups == g]
        n_g = xg.shape[0]
        v_g = scale * np.eye(n_g) + cov_re * np.ones((n_g, n_g))
        xtvx += xg.T @ np.linalg.solve(v_g, xg)
    se = np.sqrt(np.diag(np.linalg.inv(xtvx)))
    # fitlme-style t test: residual df n - p, two-sided p from scipy's t.
    from scipy import stats

    df = x.shape[0] - x.shape[1]
    t = np.asarray(result.fe_params) / se
    p_t = 2.0 * stats.t.sf(np.abs(t), df)
    out = {
        "terms": list(model.exog_names),
        "fe_params": [float(v) for v in result.fe_params],
        "cov_re": cov_re,
        "scale": scale,
        "llf": float(result.llf),
        "converged": bool(result.converged),
        "se_fitlme": [float(v) for v in se],
        "bse_fe": [float(v) for v in result.bse_fe],
        "df_residual": int(df),
        "p_fitlme": [float(v) for v in p_t],
        "n_obs": int(model.nobs),
        "n_groups": int(len(np.unique(groups))),
    }
    return out


def write(path, header, rows):
    with open(path, "w", newline="\n") as f:
        f.write(",".join(header) + "\n")
        for row in rows:
            f.write(",".join(str(v) for v in row) + "\n")


def fmt(v):
    return f"{v:.6f}"


def generate(directory):
    os.makedirs(directory, exist_ok=True)

    # 1. Balanced one-way: 8 subjects x 5 trials, y ~ 1 + (1 | Subject).
    rng = np.random.default_rng(7001)
    rows = []
    for s in range(8):
        b = rng.normal(0.0, 2.0)
        for _ in range(5):
            rows.append((f"S{s + 1:02d}", fmt(10.0 + b + rng.normal(0.0, 1.0))))
    write(os.path.join(directory, "balanced_oneway.csv"), ["Subject", "y"], rows)

    # 2. Thesis design: 12 subjects x 3 conditions x 2 sides x 3 trials,
    # y a phase-mean joint angle (deg; forefoot adduction in P2-P3).
    rng = np.random.default_rng(7002)
    effect = {"barefoot": 0.0, "shoe": 1.2, "insole": -2.1}
    side_effect = {"L": 0.0, "R": 0.6}
    rows = []
    for s in range(12):
        b = rng.normal(0.0, 3.0)
        for cond in ("barefoot", "shoe", "insole"):
            for side in ("L", "R"):
                for trial in range(3):
                    y = -4.0 + b + effect[cond] + side_effect[side] + rng.normal(0.0, 1.5)
                    rows.append((f"P{s + 1:02d}", cond, side, trial + 1, fmt(y)))
    write(os.path.join(directory, "thesis_design.csv"),
          ["Subject", "Condition", "Side", "Trial", "forefoot_adduction_p2p3_deg"], rows)

    # 3. Unbalanced: 15 subjects with 1..9 observations, two factors drawn at
    # random, some subject x condition cells empty.
    rng = np.random.default_rng(7003)
    rows = []
    for s in range(15):
        b = rng.normal(0.0, 1.0)
        n_s = int(rng.integers(1, 10))
        for _ in range(n_s):
            cond = ["barefoot", "insole_soft", "insole_stiff"][int(rng.integers(0, 3))]
            side = ["L", "R"][int(rng.integers(0, 2))]
            y = 2.0 + b + {"barefoot": 0.0, "insole_soft": 0.5, "insole_stiff": 1.1}[cond] \
                + (0.3 if side == "R" else 0.0) + rng.normal(0.0, 0.8)
            rows.append((f"S{s + 1:02d}", cond, side, fmt(y)))
    write(os.path.join(directory, "unbalanced.csv"), ["Subject", "Condition", "Side", "y"], rows)

    # 4. Unbalanced with a numeric covariate (walking speed, m/s) and a
    # reference override in the formula.
    rng = np.random.default_rng(7004)
    rows = []
    for s in range(20):
        b = rng.normal(0.0, 0.7)
        base_speed = rng.uniform(0.9, 1.5)
        n_s = int(rng.integers(2, 8))
        for _ in range(n_s):
            cond = ["barefoot", "shoe", "insole"][int(rng.integers(0, 3))]
            speed = base_speed + rng.normal(0.0, 0.08)
            y = 5.0 + b + {"barefoot": -0.4, "shoe": 0.0, "insole": 0.9}[cond] \
                + 2.0 * speed + rng.normal(0.0, 0.5)
            rows.append((f"S{s + 1:02d}", cond, f"{speed:.4f}", fmt(y)))
    write(os.path.join(directory, "unbalanced_covariate.csv"), ["Subject", "Condition", "speed", "y"], rows)

    # 5. Small between-subject variance relative to the residual (the ratio
    # is near, but not at, the boundary), unbalanced, 25 subjects.
    rng = np.random.default_rng(7005)
    rows = []
    for s in range(25):
        b = rng.normal(0.0, 0.35)
        n_s = int(rng.integers(2, 7))
        for _ in range(n_s):
            cond = ["A", "B"][int(rng.integers(0, 2))]
            y = 1.0 + b + (0.7 if cond == "B" else 0.0) + rng.normal(0.0, 1.0)
            rows.append((f"G{s + 1:02d}", cond, fmt(y)))
    write(os.path.join(directory, "small_variance.csv"), ["Group", "Treatment", "y"], rows)

    # 6. Large offset and strong subject effect: 30 subjects x 4 stiffness
    # levels (numeric labels, categorical) x 2 sides, y around 1000 so that
    # rounding of sums matters.
    rng = np.random.default_rng(7006)
    rows = []
    for s in range(30):
        b = rng.normal(0.0, 5.0)
        for k in (10, 20, 40, 80):
            for side in ("L", "R"):
                if rng.uniform() < 0.15:
                    continue
                y = 1000.0 + b + 0.05 * k + (0.4 if side == "L" else 0.0) + rng.normal(0.0, 0.9)
                rows.append((f"S{s + 1:02d}", k, side, fmt(y)))
    write(os.path.join(directory, "stiffness_levels.csv"), ["Subject", "stiffness", "Side", "y"], rows)


    # 7. Boundary: every subject's residuals sum to zero (y = mu + condition
    # effect + (u, v, -u, -v)), so the between-subject variance estimate
    # is exactly 0.
    rng = np.random.default_rng(7007)
    rows = []
    for s in range(10):
        u, v = rng.normal(0.0, 1.0, size=2)
        for cond, e in (("a", u), ("b", v), ("a", -u), ("b", -v)):
            y = 3.0 + (0.8 if cond == "b" else 0.0) + e
            rows.append((f"S{s + 1:02d}", cond, fmt(y)))
    write(os.path.join(directory, "boundary.csv"), ["Subject", "Condition", "y"], rows)

    # 8. A between-subject factor (arch type, constant within subject, as
    # in cohort comparisons) with a strong subject effect, unbalanced.
    rng = np.random.default_rng(7008)
    rows = []
    for s in range(16):
        arch = ["flat", "high", "normal"][s % 3]
        b = rng.normal(0.0, 4.0)
        for k in range(int(rng.integers(2, 9))):
            cond = ["barefoot", "insole"][k % 2]
            y = 12.0 + b + {"flat": 2.5, "high": -1.5, "normal": 0.0}[arch] \
                + (-0.9 if cond == "insole" else 0.0) + rng.normal(0.0, 1.0)
            rows.append((f"S{s + 1:02d}", arch, cond, fmt(y)))
    write(os.path.join(directory, "between_subject.csv"), ["Subject", "Arch", "Condition", "y"], rows)


def main():
    if len(sys.argv) == 5 and sys.argv[1] == "fit":
        fit(sys.argv[2], sys.argv[3], sys.argv[4])
    elif len(sys.argv) == 2 and sys.argv[1] == "batch":
        batch()
    elif len(sys.argv) == 3 and sys.argv[1] == "generate":
        generate(sys.argv[2])
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main()

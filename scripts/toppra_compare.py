#!/usr/bin/env python3
"""Side-by-side: toparm's phase-plane solver against toppra (pip install toppra==0.6.0) on
the same paths, the same arm and the same torque constraint, rest to rest.

    cargo build --release && python3 scripts/toppra_compare.py

Arms: the paper's 2-link arm (models/geering_arm.toml), the 3-link arm
(models/planar3.toml) and the 6-link chain (models/planar6.toml). toppra's inverse
dynamics is this file's, built from the same model TOML with the same formulas as
toparm's model (src/base/model.rs): kinetic energy 1/2 sum K_ab cos(theta_a - theta_b)
w_a w_b in absolute link angles theta = cumsum(q), torques u = S^T tau + R q'.

Each path is a natural cubic spline through a waypoint CSV with knots at the normalised
chord lengths (what `toparm path` builds from the CSV); two waypoints give the straight
joint-space line. toppra gets the identical spline
(SplineInterpolator(knots, waypoints, bc_type="natural")). Times are medians of repeated
solves in one process (toparm: `--repeat`).
"""
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import tomllib

import numpy as np
import toppra as ta
import toppra.algorithm as algo
import toppra.constraint as constraint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOPARM = os.environ.get("TOPARM", os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")), "release", "toparm"))
TAU = 2 * np.pi


def angle(text):
    """An angle as the CSVs write it: a number, or a multiple of pi ("-2pi")."""
    t = text.strip()
    if t.endswith("pi"):
        c = t[:-2].rstrip("*")
        return {"": 1.0, "+": 1.0, "-": -1.0}.get(c, None) * math.pi if c in ("", "+", "-") else float(c) * math.pi
    return float(t)


def read_csv(path):
    with open(path) as f:
        rows = [line.strip() for line in f if line.strip()]
    return rows[0], [[angle(v) for v in r.split(",")] for r in rows[1:]]


class Arm:
    """The model of a TOML file: toparm's inertia constants and its inverse dynamics."""

    def __init__(self, path):
        with open(path, "rb") as f:
            spec = tomllib.load(f)
        links = spec["links"]
        n = len(links)
        props = []
        for l in links:
            m, s, j = l["mass_kg"], l["mass_kg"] * l["com_m"], l["inertia_about_joint_kgm2"]
            t = l.get("tip_load")
            if t:
                m += t["mass_kg"]
                s += t["mass_kg"] * l["length_m"]
                j += t["mass_kg"] * l["length_m"] ** 2 + t["inertia_kgm2"]
            props.append((m, s, j))
        length = [l["length_m"] for l in links]
        outer = [sum(p[0] for p in props[a + 1:]) for a in range(n)]
        k = np.zeros((n, n))
        for a in range(n):
            k[a, a] = props[a][2] + length[a] ** 2 * outer[a]
            for b in range(a + 1, n):
                k[a, b] = k[b, a] = length[a] * (props[b][1] + length[b] * outer[b])
        self.n, self.k = n, k
        self.gm = np.array([props[a][1] + length[a] * outer[a] for a in range(n)])
        self.gravity = np.array(spec.get("gravity_mps2", [0.0, 0.0]))
        self.friction = np.array([l.get("viscous_friction_Nms", 0.0) for l in links])
        self.umax = np.array([l["torque_limit_Nm"] for l in links])
        self.s = np.tril(np.ones((n, n)))

    def inv_dyn(self, q, qd, qdd):
        th, w, wd = self.s @ q, self.s @ qd, self.s @ qdd
        d = th[:, None] - th[None, :]
        tau = (self.k * np.cos(d)) @ wd + (self.k * np.sin(d)) @ (w * w)
        tau -= (-np.sin(th) * self.gravity[0] + np.cos(th) * self.gravity[1]) * self.gm
        return self.s.T @ tau + self.friction * qd


def toppra_T(arm, wp, n, repeats=5):
    wp = np.array(wp)
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))]
    ss = d / d[-1]
    path = ta.SplineInterpolator(ss, wp, bc_type="natural") if len(wp) > 2 else ta.SplineInterpolator(ss, wp)
    pc = constraint.JointTorqueConstraint(arm.inv_dyn, np.c_[-arm.umax, arm.umax], np.zeros(arm.n),
                                          discretization_scheme=constraint.DiscretizationType.Interpolation)
    inst = algo.TOPPRA([pc], path, gridpoints=np.linspace(0, 1, n + 1), parametrizer="ParametrizeConstAccel")
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = inst.compute_trajectory(0, 0)
        times.append(time.perf_counter() - t0)
    return traj.duration, sorted(times)[len(times) // 2]


def toparm_T(model, csv, n, tol="inf", repeat=21):
    out = subprocess.run([TOPARM, "--model", model, "path", csv, "--grid", str(n), "--tol", tol,
                          "--repeat", str(repeat), "--json"], check=True, capture_output=True, text=True).stdout
    v = json.loads(out)
    return v["T"], v["solve_s"], v["grid"]


def temp_csv(header, wp):
    f = tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False)
    f.write(header + "\n" + "".join(",".join(repr(x) for x in p) + "\n" for p in wp))
    f.close()
    return f.name


def table(cases):
    print("| arm | path | solver | grid | T (s) | error vs converged (s) | time (ms) |")
    print("|---|---|---|---|---|---|---|")
    for model, name, csv in cases:
        arm = Arm(os.path.join(ROOT, model))
        _, wp = read_csv(csv)
        # The reference: one pass at grid 64000 (docs/results.md). A tol of 1e-9 is not
        # reached in 6 doublings (|T(64000) - T(32000)| = 6.6e-9 to 1.4e-7 s on these paths),
        # and `toparm path` exits 1 when it does not converge.
        ref, _, g = toparm_T(model, csv, 64000, tol="inf")
        label = f"{arm.n}-link"
        for n in (250, 500, 1000, 2000):
            t, s = toppra_T(arm, wp, n)
            print(f"| {label} | {name} | toppra 0.6 | {n} | {t:.6f} | {t - ref:+.1e} | {s * 1e3:.2f} |")
        for n in (250, 500, 1000, 2000):
            t, s, _ = toparm_T(model, csv, n)
            print(f"| {label} | {name} | toparm | {n} | {t:.6f} | {t - ref:+.1e} | {s * 1e3:.3f} |")
        print(f"| {label} | {name} | toparm, converged | {g} | {ref:.9f} | | |")


def main():
    os.chdir(ROOT)
    geering = "models/geering_arm.toml"
    lines = [temp_csv("phi_rad,psi_rad", [[0.0, 0.0], [0.76, -TAU]]),
             temp_csv("phi_rad,psi_rad", [[0.0, 0.0], [np.pi, -TAU]])]
    cases = [
        (geering, "line to (0.76, -2pi)", lines[0]),
        (geering, "line to (pi, -2pi)", lines[1]),
        (geering, "scenarios/paths/spline4.csv", "scenarios/paths/spline4.csv"),
        ("models/planar3.toml", "scenarios/paths/arm3_spline.csv", "scenarios/paths/arm3_spline.csv"),
        ("models/planar6.toml", "scenarios/paths/arm6_spline.csv", "scenarios/paths/arm6_spline.csv"),
    ]
    try:
        table(cases)
        # The way users call it: the CSV, one pass at the default grid, median of 200.
        print()
        print("| arm | path | toppra 0.6, grid 1000 (ms) | toparm --tol inf --repeat 200 (ms) | ratio |")
        print("|---|---|---|---|---|")
        for model, name, csv in cases[2:]:
            arm = Arm(os.path.join(ROOT, model))
            _, wp = read_csv(csv)
            _, s_tp = toppra_T(arm, wp, 1000, repeats=21)
            _, s_us, _ = toparm_T(model, csv, 1000, repeat=200)
            print(f"| {arm.n}-link | {name} | {s_tp * 1e3:.2f} | {s_us * 1e3:.3f} | {s_tp / s_us:.0f}x |")
    finally:
        for f in lines:
            os.unlink(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Side-by-side: toparm's phase-plane solver against toppra (pip install toppra) on
the same paths, the same arm (the paper's 2-link arm, |u1| <= 25, |u2| <= 9 N m) and the
same torque constraint, rest to rest.

    cargo build --release && python3 scripts/toppra_compare.py

Each path is a natural cubic spline through waypoints with knots at the normalised
chord lengths (what `toparm path` builds from a waypoint CSV); two waypoints give the
straight joint-space line. toppra gets the identical spline
(SplineInterpolator(knots, waypoints, bc_type="natural")). Times are medians of repeated
solves in one process (toparm: `--repeat`).
"""
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import toppra as ta
import toppra.algorithm as algo
import toppra.constraint as constraint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOPARM = os.environ.get("TOPARM", os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")), "release", "toparm"))
# Absolute-angle inertia constants of the paper's arm (models/geering_arm.toml).
K11, K12, K22 = 4.96, 1.35, 0.815
TAU = 2 * np.pi
PATHS = {
    "line to (0.76, -2pi)": [[0.0, 0.0], [0.76, -TAU]],
    "line to (pi, -2pi)": [[0.0, 0.0], [np.pi, -TAU]],
    "spline (0,0) (0.5,-1) (1.2,-3) (0.76,-2pi)": [[0.0, 0.0], [0.5, -1.0], [1.2, -3.0], [0.76, -TAU]],
}


def inv_dyn(q, qd, qdd):
    c = np.cos(q[1])
    s = np.sin(q[1])
    m = np.array([[K11 + 2 * K12 * c + K22, K12 * c + K22], [K12 * c + K22, K22]])
    h = K12 * s
    cor = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
    return m @ qdd + cor


def toppra_T(wp, n):
    wp = np.array(wp)
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))]
    ss = d / d[-1]
    path = ta.SplineInterpolator(ss, wp, bc_type="natural") if len(wp) > 2 else ta.SplineInterpolator(ss, wp)
    pc = constraint.JointTorqueConstraint(inv_dyn, np.array([[-25.0, 25.0], [-9.0, 9.0]]), np.zeros(2),
                                          discretization_scheme=constraint.DiscretizationType.Interpolation)
    inst = algo.TOPPRA([pc], path, gridpoints=np.linspace(0, 1, n + 1), parametrizer="ParametrizeConstAccel")
    best = []
    for _ in range(5):
        t0 = time.perf_counter()
        traj = inst.compute_trajectory(0, 0)
        best.append(time.perf_counter() - t0)
    return traj.duration, sorted(best)[len(best) // 2]


def toparm_T(wp, n, tol="inf"):
    with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as f:
        f.write("phi_rad,psi_rad\n" + "".join(f"{a!r},{b!r}\n" for a, b in wp))
    out = subprocess.run([TOPARM, "path", f.name, "--grid", str(n), "--tol", tol, "--repeat", "21", "--json"],
                         check=True, capture_output=True, text=True).stdout
    os.unlink(f.name)
    v = json.loads(out)
    return v["T"], v["solve_s"], v["grid"]


def main():
    print("| path | solver | grid | T (s) | error vs converged (s) | time (ms) |")
    print("|---|---|---|---|---|---|")
    for name, wp in PATHS.items():
        ref, _, g = toparm_T(wp, 1000, tol="1e-9")
        for n in (250, 500, 1000, 2000):
            t, s = toppra_T(wp, n)
            print(f"| {name} | toppra 0.6 | {n} | {t:.6f} | {t - ref:+.1e} | {s * 1e3:.2f} |")
        for n in (250, 500, 1000, 2000):
            t, s, _ = toparm_T(wp, n)
            print(f"| {name} | toparm | {n} | {t:.6f} | {t - ref:+.1e} | {s * 1e3:.3f} |")
        print(f"| {name} | toparm, converged | {g} | {ref:.9f} | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

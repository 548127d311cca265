#!/usr/bin/env python3
"""An independent solve of toparm's `global` problem: CasADi + IPOPT, multiple shooting,
many naive initial guesses.

It reads a toparm scenario TOML (and the model file it names) and poses the problem
without any toparm code:

- the planar 2-link arm of the model file, in relative joint angles q = (phi, psi):
  M(q) q'' + c(q, q') = u - b q', with the inertia constants of the kinetic energy in
  absolute link angles, K11 = J1 + l1^2 (m2 + m_load), K12 = l1 (m2 r2 + m_load l2),
  K22 = J2 + m_load l2^2 + J_load (the paper's J5, J6, J7);
- |u_i| <= torque_limit_Nm, the joint position limits of the model file;
- rest to rest, from the scenario's start (default the origin) to its goal, with the
  goal's psi + k 2 pi (k = -1, 0, 1, inside the limits) too where `planner.same_pose`;
- every link capsule (segment from joint to joint, radius radius_m) keeps
  `clearance_margin_m` from every obstacle (discs; convex polygons through a separating
  line per sample, an exact reformulation of the distance bound);
- minimum final time T.

Multiple shooting on N uniform intervals, one constant torque per interval, RK4 with S
substeps per interval; the clearance is imposed at every node and every substep's end.
Every naive guess (straight lines, sine detours in each joint, seeded random smooth
perturbations, several T) is solved on a coarse mesh; the best distinct coarse optima
are then solved again on the fine mesh, warm-started with their own torques. On 120
uniform intervals T lies 2e-6 to 1e-4 above the continuous optimum (piecewise-constant
torques); --free-mesh takes that away where it converges. The best fine solution is checked
independently: its piecewise-constant torques integrated by a fine RK4, the final state
error and the exact clearance on that fine grid.

Usage: scripts/casadi_global.py SCENARIO.toml [--n 120] [--coarse-n 40] [--guesses 16]
       [--margin M] [--free-mesh]
Prints one JSON object on stdout.
"""

import argparse
import json
import math
import os
import re
import sys
import time
import tomllib

import casadi as ca
import numpy as np

TAU = 2.0 * math.pi


# ---------------------------------------------------------------------------- inputs
def parse_angle(v):
    """toparm's angle syntax: a number, or a multiple of pi ("-2pi", "pi/2", "2*pi")."""
    if isinstance(v, (int, float)):
        return float(v)
    t = v.strip().lower().replace(" ", "")
    try:
        return float(t)
    except ValueError:
        pass
    num, den = t.split("/", 1) if "/" in t else (t, "1")
    if not num.endswith("pi"):
        raise ValueError(f"not an angle: {v!r}")
    c = num[:-2].rstrip("*")
    c = {"": 1.0, "+": 1.0, "-": -1.0}[c] if c in ("", "+", "-") else float(c)
    return c * math.pi / float(den)


class Arm:
    """The planar 2-link arm of a toparm model file."""

    def __init__(self, model):
        links = model["links"]
        if len(links) != 2:
            raise SystemExit("casadi_global.py: only 2-link arms")
        g = model.get("gravity_mps2", [0.0, 0.0])
        if any(abs(x) > 0 for x in g):
            raise SystemExit("casadi_global.py: gravity is not modelled here")
        l1, l2 = (float(l["length_m"]) for l in links)
        load = links[1].get("tip_load", {})
        m_load = float(load.get("mass_kg", 0.0))
        j_load = float(load.get("inertia_kgm2", 0.0))
        m2, r2 = float(links[1]["mass_kg"]), float(links[1]["com_m"])
        self.k11 = float(links[0]["inertia_about_joint_kgm2"]) + l1 * l1 * (m2 + m_load)
        self.k12 = l1 * (m2 * r2 + m_load * l2)
        self.k22 = float(links[1]["inertia_about_joint_kgm2"]) + m_load * l2 * l2 + j_load
        self.l = (l1, l2)
        self.umax = [float(l["torque_limit_Nm"]) for l in links]
        self.radius = [float(l["radius_m"]) for l in links]
        self.friction = [float(l.get("viscous_friction_Nms", 0.0)) for l in links]
        self.limits = [
            [float(x) for x in l.get("position_limits_rad", [-math.inf, math.inf])] for l in links
        ]

    def accel(self, q, qd, u, lib):
        """q'' (works on casadi symbols with lib=ca and on floats with lib=math)."""
        c, s = lib.cos(q[1]), lib.sin(q[1])
        m11 = self.k11 + self.k22 + 2.0 * self.k12 * c
        m12 = self.k22 + self.k12 * c
        m22 = self.k22
        h = self.k12 * s
        r1 = u[0] - self.friction[0] * qd[0] + h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1])
        r2 = u[1] - self.friction[1] * qd[1] - h * qd[0] * qd[0]
        det = m11 * m22 - m12 * m12
        return [(m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det]

    def xdot(self, x, u, lib):
        a = self.accel([x[0], x[1]], [x[2], x[3]], u, lib)
        return [x[2], x[3], a[0], a[1]]

    def joints(self, q, lib):
        """Base, elbow and tip (m)."""
        e = [self.l[0] * lib.cos(q[0]), self.l[0] * lib.sin(q[0])]
        t = [e[0] + self.l[1] * lib.cos(q[0] + q[1]), e[1] + self.l[1] * lib.sin(q[0] + q[1])]
        return [[0.0, 0.0], e, t]


def read_scenario(path):
    """A scenario file and the model file it names (relative to it), as TOML tables."""
    with open(path, "rb") as f:
        sc = tomllib.load(f)
    here = os.path.dirname(os.path.abspath(path))
    with open(os.path.join(here, sc["model"]), "rb") as f:
        model = tomllib.load(f)
    return sc, model


def load_scenario(path):
    sc, model = read_scenario(path)
    arm = Arm(model)
    start = [parse_angle(v) for v in sc.get("start", {}).get("q_rad", [0.0, 0.0])]
    goal = [parse_angle(v) for v in sc["goal"]["q_rad"]]
    planner = sc.get("planner", {})
    same_pose = bool(planner.get("same_pose", False))
    goals = [goal]
    if same_pose:
        for k in (-1.0, 1.0):
            g = [goal[0], goal[1] + k * TAU]
            if all(arm.limits[i][0] <= g[i] <= arm.limits[i][1] for i in range(2)):
                goals.append(g)
    margin = float(sc.get("clearance_margin_m", 0.0))
    obstacles = sc.get("obstacles", [])
    for o in obstacles:
        if o["shape"] not in ("circle", "polygon"):
            raise SystemExit(f"unknown obstacle shape {o['shape']}")
    return dict(arm=arm, start=start, goals=goals, margin=margin, obstacles=obstacles,
                name=sc.get("name", os.path.basename(path)))


# ------------------------------------------------------------------ exact geometry (numpy)
def seg_point_dist(p, a, b):
    ab = (b[0] - a[0], b[1] - a[1])
    l2 = ab[0] ** 2 + ab[1] ** 2
    t = 0.0 if l2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2))
    return math.hypot(p[0] - a[0] - t * ab[0], p[1] - a[1] - t * ab[1])


def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _seg_intersect(a, b, c, d):
    d1, d2 = _cross(a, b, c), _cross(a, b, d)
    d3, d4 = _cross(c, d, a), _cross(c, d, b)
    return d1 * d2 <= 0 and d3 * d4 <= 0 and not (d1 == d2 == 0)


def capsule_clearance(a, b, r, o):
    """Signed distance of the capsule (segment a-b, radius r) to obstacle o (m); negative
    where they overlap (then only a lower bound of the depth: -r)."""
    if o["shape"] == "circle":
        return seg_point_dist(o["center_m"], a, b) - o["radius_m"] - r
    v = o["vertices_m"]
    n = len(v)
    inside = lambda p: all(_cross(v[i], v[(i + 1) % n], p) >= 0 for i in range(n))
    if inside(a) or inside(b) or any(_seg_intersect(a, b, v[i], v[(i + 1) % n]) for i in range(n)):
        return -r
    d = min(
        min(seg_point_dist(a, v[i], v[(i + 1) % n]), seg_point_dist(b, v[i], v[(i + 1) % n]),
            seg_point_dist(v[i], a, b))
        for i in range(n)
    )
    return d - r


def arm_clearance(arm, q, obstacles):
    j = arm.joints(q, math)
    return min(
        (capsule_clearance(j[l], j[l + 1], arm.radius[l], o) for l in range(2) for o in obstacles),
        default=math.inf,
    )


# ------------------------------------------------------------------------- the NLP
class Transcription:
    """Minimum time to one goal on N intervals with S RK4 substeps each."""

    def __init__(self, prob, goal, n, substeps, t_max=4.0, free_mesh=False, warm=False):
        arm, obs = prob["arm"], prob["obstacles"]
        self.arm, self.obs, self.n, self.s = arm, obs, n, substeps
        self.goal, self.start, self.margin = goal, prob["start"], prob["margin"]
        self.discs = [o for o in obs if o["shape"] == "circle"]
        self.polys = [o for o in obs if o["shape"] == "polygon"]
        npoly = len(self.polys) * 2  # one separating direction per link and polygon
        self.npoly = npoly
        # One interval: x_next and the states after each substep.
        x = ca.SX.sym("x", 4)
        v = ca.SX.sym("v", 2)
        h = ca.SX.sym("h")
        u = [arm.umax[0] * v[0], arm.umax[1] * v[1]]
        f = lambda x: ca.vertcat(*arm.xdot(x, u, ca))
        dt = h / substeps
        xs, xi = [], x
        for _ in range(substeps):
            k1 = f(xi)
            k2 = f(xi + 0.5 * dt * k1)
            k3 = f(xi + 0.5 * dt * k2)
            k4 = f(xi + dt * k3)
            xi = xi + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            xs.append(xi)
        self.F = ca.Function("F", [x, v, h], [xi, ca.horzcat(*xs[:-1]) if substeps > 1 else ca.SX(4, 0)])
        # Clearance rows at a configuration: discs exact, polygons by a separating line.
        q = ca.SX.sym("q", 2)
        th = ca.SX.sym("th", max(npoly, 1))
        jts = arm.joints([q[0], q[1]], ca)
        rows = []
        for l in range(2):
            a, b = jts[l], jts[l + 1]
            for o in self.discs:
                c = o["center_m"]
                abx, aby = b[0] - a[0], b[1] - a[1]
                t = ((c[0] - a[0]) * abx + (c[1] - a[1]) * aby) / (abx * abx + aby * aby)
                t = ca.fmin(1.0, ca.fmax(0.0, t))
                dx, dy = c[0] - a[0] - t * abx, c[1] - a[1] - t * aby
                rows.append(ca.sqrt(dx * dx + dy * dy + 1e-14) - o["radius_m"] - arm.radius[l] - self.margin)
        for l in range(2):
            a, b = jts[l], jts[l + 1]
            for pi, o in enumerate(self.polys):
                ang = th[2 * pi + l]
                nx, ny = ca.cos(ang), ca.sin(ang)
                for vv in o["vertices_m"]:
                    for p in (a, b):
                        # the polygon on the far side of the line, the capsule (r + margin) near
                        rows.append(nx * (vv[0] - p[0]) + ny * (vv[1] - p[1]) - arm.radius[l] - self.margin)
        self.nrows = len(rows)
        self.C = ca.Function("C", [q, th], [ca.vertcat(*rows) if rows else ca.SX(0, 1)])
        # T's upper bound: far above any motion of these arms (about 1 s), and low enough
        # that the clearance samples stay close together (a slow motion far beyond it
        # would be a local solution that slips through an obstacle between samples).
        self.t_max = t_max
        self.free_mesh = free_mesh
        self.warm = warm
        self._build()

    def _build(self):
        n, s = self.n, self.s
        T = ca.SX.sym("T")
        X = ca.SX.sym("X", 4, n + 1)
        V = ca.SX.sym("V", 2, n)
        W = ca.SX.sym("W", n) if self.free_mesh else ca.SX(0, 1)
        nth = max(self.npoly, 1)
        TH = ca.SX.sym("TH", nth, n * s) if self.npoly else ca.SX(0, 0)
        g, lbg, ubg = [], [], []
        for k in range(n):
            h = T * W[k] if self.free_mesh else T / n
            xn, inner = self.F(X[:, k], V[:, k], h)
            g.append(xn - X[:, k + 1])
            lbg += [0.0] * 4
            ubg += [0.0] * 4
            if self.nrows:
                pts = [X[:, k]] + [inner[:, j] for j in range(s - 1)]
                for j, p in enumerate(pts):
                    thj = TH[:, k * s + j] if self.npoly else ca.SX.zeros(1)
                    g.append(self.C(p[0:2], thj))
                    lbg += [0.0] * self.nrows
                    ubg += [ca.inf] * self.nrows
        if self.free_mesh:
            g.append(ca.sum1(W) - 1.0)
            lbg.append(0.0)
            ubg.append(0.0)
        z = ca.vertcat(T, ca.vec(X), ca.vec(V), W, ca.vec(TH) if self.npoly else ca.SX(0, 1))
        self.nz = z.shape[0]
        self.lbg, self.ubg = lbg, ubg
        # With free interval lengths, those between two switches trade length freely: a
        # tiny pull towards the uniform mesh (at most ~1e-8 s) makes the optimum unique.
        f = T + 1e-6 * n * ca.sumsqr(W - 1.0 / n) if self.free_mesh else T
        nlp = {"x": z, "f": f, "g": ca.vertcat(*g)}
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": 600, "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-7,
            "ipopt.constr_viol_tol": 1e-10,
        }
        if self.warm:
            # From a converged coarser solution: a small monotone barrier and the start
            # barely pushed off its bounds keep the solve in that solution's homotopy
            # class (IPOPT's default start threw some into another, 1.85 s, class).
            opts.update({"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-4,
                         "ipopt.bound_push": 1e-8, "ipopt.bound_frac": 1e-8})
        self.solver = ca.nlpsol("S", "ipopt", nlp, opts)
        lbx = -np.inf * np.ones(self.nz)
        ubx = np.inf * np.ones(self.nz)
        lbx[0], ubx[0] = 0.05, self.t_max
        ix = lambda k: 1 + 4 * k
        for k in range(n + 1):
            for j in range(2):
                lo, hi = self.arm.limits[j]
                lbx[ix(k) + j], ubx[ix(k) + j] = lo, hi
        for j in range(4):
            s0 = (self.start + [0.0, 0.0])[j]
            lbx[ix(0) + j] = ubx[ix(0) + j] = s0
        iv = 1 + 4 * (n + 1)
        lbx[iv:iv + 2 * n] = -1.0
        ubx[iv:iv + 2 * n] = 1.0
        if self.free_mesh:
            # interval lengths free between a quarter and four times the uniform one
            lbx[iv + 2 * n:iv + 3 * n] = 0.25 / n
            ubx[iv + 2 * n:iv + 3 * n] = 4.0 / n
        self.lbx, self.ubx = lbx, ubx
        self.set_goal(self.goal)

    def set_goal(self, goal):
        """The goal enters through the last node's bounds only: one solver serves every
        goal winding."""
        self.goal = list(goal)
        i = 1 + 4 * self.n
        for j in range(4):
            self.lbx[i + j] = self.ubx[i + j] = (self.goal + [0.0, 0.0])[j]

    def pack(self, T, X, V, TH=None, w=None):
        parts = [np.array([T]), X.T.reshape(-1), V.T.reshape(-1)]
        if self.free_mesh:
            parts.append(np.full(self.n, 1.0 / self.n) if w is None else np.asarray(w))
        if self.npoly:
            parts.append(TH.T.reshape(-1))
        return np.concatenate(parts)

    def unpack(self, z):
        n = self.n
        T = float(z[0])
        X = np.array(z[1:1 + 4 * (n + 1)]).reshape(n + 1, 4).T
        V = np.array(z[1 + 4 * (n + 1):1 + 4 * (n + 1) + 2 * n]).reshape(n, 2).T
        i = 1 + 4 * (n + 1) + 2 * n
        w = np.array(z[i:i + n]) if self.free_mesh else np.full(n, 1.0 / n)
        return T, X, V, w

    def thetas_for(self, X_samples):
        """A separating direction per sample, link and polygon: from the link's nearest
        point towards the polygon's centroid."""
        if not self.npoly:
            return None
        TH = np.zeros((self.npoly, X_samples.shape[1]))
        for i in range(X_samples.shape[1]):
            jts = self.arm.joints(X_samples[0:2, i], math)
            for l in range(2):
                a, b = jts[l], jts[l + 1]
                for pi, o in enumerate(self.polys):
                    c = np.mean(np.array(o["vertices_m"]), axis=0)
                    ab = np.subtract(b, a)
                    t = np.clip(np.dot(c - a, ab) / np.dot(ab, ab), 0, 1)
                    d = c - (np.array(a) + t * ab)
                    TH[2 * pi + l, i] = math.atan2(d[1], d[0])
        return TH

    def sample_states(self, T, X, V, w):
        """The states where the clearance is imposed, in the order of TH's columns."""
        out = []
        for k in range(self.n):
            _, inner = self.F(X[:, k], V[:, k], T * w[k])
            inner = np.array(inner)
            out.append(X[:, k:k + 1])
            for j in range(self.s - 1):
                out.append(inner[:, j:j + 1])
        return np.hstack(out)

    def solve(self, T, X, V, TH=None, w=None):
        if w is None:
            w = np.full(self.n, 1.0 / self.n)
        if self.npoly and TH is None:
            TH = self.thetas_for(self.sample_states(T, X, V, w))
        z0 = self.pack(T, X, V, TH, w)
        z0 = np.clip(z0, self.lbx, self.ubx)
        r = self.solver(x0=z0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        z = np.array(r["x"]).reshape(-1)
        g = np.array(r["g"]).reshape(-1)
        viol = max(0.0, float(np.max(np.maximum(np.array(self.lbg) - g, g - np.array(self.ubg)))))
        Tn, Xn, Vn, wn = self.unpack(z)
        THn = np.array(z[self.nz - self.npoly * self.n * self.s:]).reshape(self.n * self.s, self.npoly).T if self.npoly else None
        return dict(T=Tn, X=Xn, V=Vn, TH=THn, w=wn, status=st["return_status"],
                    ok=st["return_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and viol < 1e-7,
                    viol=viol, iters=st["iter_count"])


# ------------------------------------------------------------------------- guesses
def smooth_law(tau):
    """Rest-to-rest time law s(tau) and ds/dtau."""
    return 3 * tau ** 2 - 2 * tau ** 3, 6 * tau - 6 * tau ** 2


def guess_from_path(tr, path, dpath, T):
    """Nodes on a joint path p(s) with the smooth time law, torques by inverse dynamics
    (clipped to the bounds)."""
    n, arm = tr.n, tr.arm
    tau = np.linspace(0, 1, n + 1)
    s, ds = smooth_law(tau)
    X = np.zeros((4, n + 1))
    for k in range(n + 1):
        q = path(s[k])
        dq = dpath(s[k]) * ds[k] / T
        X[:, k] = [q[0], q[1], dq[0], dq[1]]
    V = np.zeros((2, n))
    h = T / n
    for k in range(n):
        qdd = (X[2:4, k + 1] - X[2:4, k]) / h
        q, qd = X[0:2, k], X[2:4, k]
        # inverse dynamics: u = M qdd + c + b qd
        c, sn = math.cos(q[1]), math.sin(q[1])
        m11 = arm.k11 + arm.k22 + 2 * arm.k12 * c
        m12 = arm.k22 + arm.k12 * c
        hh = arm.k12 * sn
        u1 = m11 * qdd[0] + m12 * qdd[1] - hh * (2 * qd[0] * qd[1] + qd[1] ** 2) + arm.friction[0] * qd[0]
        u2 = m12 * qdd[0] + arm.k22 * qdd[1] + hh * qd[0] ** 2 + arm.friction[1] * qd[1]
        V[:, k] = np.clip([u1 / arm.umax[0], u2 / arm.umax[1]], -1, 1)
    return T, X, V


def random_family(rng, k):
    """A seeded random smooth perturbation: three sine modes per joint."""
    coef = rng.normal(size=(3, 2)) * np.array([0.8, 1.6]) / np.array([[1], [2], [3]])
    return (f"random {k}", np.zeros(2), coef)


def guesses(start, goal, count, rng):
    """Naive paths: the straight line, sine detours in each joint (both signs, two sizes),
    then seeded random smooth perturbations; T cycles through several guesses."""
    q0, q1 = np.array(start), np.array(goal)
    fams = [("line", np.zeros(2), [])]
    # detours (joint, size) in the order the guesses take them: the elbow's first, both
    # signs of each, a random one between the sizes
    order = [(1, 1.2), (0, 0.7), None, (1, 2.4), (0, 1.4)]
    k = 0
    for item in order:
        if item is None:
            fams.append(random_family(rng, k))
            k += 1
            continue
        j, a = item
        for sg in (1, -1):
            d = np.zeros(2)
            d[j] = sg * a
            fams.append((f"detour q{j + 1} {sg * a:+.1f}", d, []))
    while len(fams) < count:
        fams.append(random_family(rng, k))
        k += 1
    out = []
    dist = np.linalg.norm(q1 - q0)
    for i, (label, d, coef) in enumerate(fams[:count]):
        def path(s, d=d, coef=coef):
            q = q0 + s * (q1 - q0) + d * math.sin(math.pi * s)
            for m, c in enumerate(coef):
                q = q + c * math.sin((m + 1) * math.pi * s)
            return q

        def dpath(s, d=d, coef=coef):
            dq = (q1 - q0) + d * math.pi * math.cos(math.pi * s)
            for m, c in enumerate(coef):
                dq = dq + c * (m + 1) * math.pi * math.cos((m + 1) * math.pi * s)
            return dq

        T = (0.7 + 0.2 * dist) * (1.0, 1.3, 1.7)[i % 3]
        out.append((label, path, dpath, T))
    return out


# ---------------------------------------------------------------------- verification
def verify(prob, goal, sol, fine=64):
    """Integrate the piecewise-constant torques with `fine` RK4 steps per interval and
    check the goal and the exact clearance at every fine step."""
    arm = prob["arm"]
    T, V, w = sol["T"], sol["V"], sol["w"]
    n = V.shape[1]
    dtmin = 1e9
    x = np.array(prob["start"] + [0.0, 0.0], dtype=float)
    f = lambda x, u: np.array(arm.xdot(x, u, math))
    minc = arm_clearance(arm, x[0:2], prob["obstacles"])
    lim = 0.0
    for k in range(n):
        u = [arm.umax[0] * V[0, k], arm.umax[1] * V[1, k]]
        dt = T * w[k] / fine
        dtmin = min(dt, dtmin)
        for _ in range(fine):
            k1 = f(x, u)
            k2 = f(x + 0.5 * dt * k1, u)
            k3 = f(x + 0.5 * dt * k2, u)
            k4 = f(x + dt * k3, u)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            minc = min(minc, arm_clearance(arm, x[0:2], prob["obstacles"]))
            for j in range(2):
                lo, hi = arm.limits[j]
                lim = max(lim, lo - x[j], x[j] - hi)
    err = float(np.max(np.abs(x - np.array(goal + [0.0, 0.0]))))
    return dict(final_state_error=err, min_clearance_m=minc,
                clearance_violation_m=max(0.0, prob["margin"] - minc),
                joint_limit_violation_rad=max(0.0, lim), dt_s=dtmin)


def resample(sol, n, tr):
    """A solution on n = r m intervals from one on m: the same piecewise-constant torques,
    the new nodes integrated inside each old interval with the fine transcription's own
    RK4 map (so the warm start is the old motion, continuity defects ~ RK4 error only)."""
    T, V = sol["T"], sol["V"]
    m = V.shape[1]
    if n % m:
        raise SystemExit(f"--n {n} must be a multiple of --coarse-n {m}")
    r = n // m
    V2 = np.repeat(V, r, axis=1)
    X2 = np.zeros((4, n + 1))
    X2[:, 0] = sol["X"][:, 0]
    for k in range(m):
        x = sol["X"][:, k]
        for j in range(r):
            x = np.array(tr.F(x, V2[:, k * r + j], T / n)[0]).reshape(-1)
            X2[:, k * r + j + 1] = x
        X2[:, (k + 1) * r] = sol["X"][:, k + 1]
    return T, X2, V2


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--n", type=int, default=120, help="fine mesh intervals (a multiple of --coarse-n)")
    ap.add_argument("--coarse-n", type=int, default=40, help="coarse mesh intervals (multi-start)")
    ap.add_argument("--substeps", type=int, default=3, help="RK4 substeps per interval")
    ap.add_argument("--guesses", type=int, default=16, help="naive guesses per goal winding")
    ap.add_argument("--refine-top", type=int, default=3, help="distinct coarse optima refined")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--margin", type=float,
                    help="clearance margin (m) instead of the scenario's clearance_margin_m, e.g. "
                         "the margin plus toparm's contact_buffer_m (1e-4) to pose the problem "
                         "toparm's refinement solves at its touches")
    ap.add_argument("--free-mesh", action="store_true",
                    help="a last solve with free interval lengths (slow: 10 - 40 s; its result "
                         "is kept only where the fine replay keeps the margin to 1e-4 m)")
    a = ap.parse_args()
    t0 = time.time()
    prob = load_scenario(a.scenario)
    if a.margin is not None:
        prob["margin"] = a.margin
    rng = np.random.default_rng(a.seed)
    coarse = []
    tried = conv = 0
    tr = Transcription(prob, prob["goals"][0], a.coarse_n, a.substeps)
    for goal in prob["goals"]:
        tr.set_goal(goal)
        for label, path, dpath, T in guesses(prob["start"], goal, a.guesses, rng):
            tried += 1
            r = tr.solve(*guess_from_path(tr, path, dpath, T))
            if r["ok"]:
                # The coarse solution replayed at 8 RK4 steps per substep: a solution
                # that slips between the clearance samples is no solution.
                r["verify"] = verify(prob, goal, r, fine=8 * a.substeps)
                if r["verify"]["clearance_violation_m"] > 1e-3 or r["verify"]["final_state_error"] > 1e-3:
                    r["ok"] = False
                    continue
                conv += 1
                r.update(goal=goal, guess=label, T_guess=T)
                coarse.append(r)
    coarse.sort(key=lambda r: r["T"])
    distinct = []
    for r in coarse:
        if all(abs(r["T"] - d["T"]) > 1e-6 * d["T"] or r["goal"] != d["goal"] for d in distinct):
            distinct.append(r)
    t_coarse = time.time() - t0
    fine = []
    trs = {}

    def transcription(goal, free):
        if free not in trs:
            trs[free] = Transcription(prob, goal, a.n, a.substeps, free_mesh=free, warm=True)
        trs[free].set_goal(goal)
        return trs[free]

    def accept(f, goal):
        if not f["ok"]:
            return False
        f["verify"] = verify(prob, goal, f)
        v = f["verify"]
        return v["clearance_violation_m"] < 1e-4 and v["final_state_error"] < 1e-5

    for r in distinct[:a.refine_top]:
        tr_f = transcription(r["goal"], False)
        f = tr_f.solve(*resample(r, a.n, tr_f))
        f.update(goal=r["goal"], guess=r["guess"], T_coarse=r["T"], stage="uniform")
        if not accept(f, r["goal"]):
            continue
        fine.append(f)
    if a.free_mesh and fine:
        # The same mesh with free interval lengths, from the uniform solutions within
        # 0.1 % of the best: the switches need not fall on the uniform grid, which takes
        # the piecewise-constant torques' excess over the continuous optimum away
        # (type 3, free: 9.5e-5 relative at N = 100 uniform, 3e-9 with a free mesh).
        best_u = min(f["T"] for f in fine)
        for f in [f for f in fine if f["T"] <= 1.001 * best_u]:
            p = transcription(f["goal"], True).solve(f["T"], f["X"], f["V"], f["TH"])
            p.update(goal=f["goal"], guess=f["guess"], T_coarse=f["T_coarse"],
                     T_uniform=f["T"], stage="free mesh")
            if accept(p, f["goal"]):
                fine.append(p)
    fine.sort(key=lambda r: r["T"])
    best = fine[0] if fine else None
    out = {
        "scenario": prob["name"],
        "T": best["T"] if best else None,
        "goal": best["goal"] if best else None,
        "best_guess": best["guess"] if best else None,
        "N": a.n, "coarse_N": a.coarse_n, "substeps": a.substeps,
        "margin_m": prob["margin"],
        "guesses": tried, "converged": conv,
        "coarse_optima": [dict(T=d["T"], goal=d["goal"], guess=d["guess"]) for d in distinct[:8]],
        "stage": best["stage"] if best else None,
        "T_uniform": (best.get("T_uniform", best["T"])) if best else None,
        "fine": [dict(T=f["T"], goal=f["goal"], guess=f["guess"], T_coarse=f["T_coarse"],
                      stage=f["stage"], iters=f["iters"],
                      clearance_violation_m=f["verify"]["clearance_violation_m"]) for f in fine],
        "verify": best["verify"] if best else None,
        "torques": best["V"].T.tolist() if best else None,
        "fractions": best["w"].tolist() if best else None,
        "coarse_s": t_coarse,
        "time_s": time.time() - t0,
    }
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()

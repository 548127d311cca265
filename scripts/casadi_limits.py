#!/usr/bin/env python3
"""An independent solve of toparm's minimum-time point-to-point problem for a planar
n-link arm (n = 1..6) with the joint position limits imposed at every RK4 substep end:
CasADi + IPOPT, multiple shooting, one initial guess.

It reads a toparm scenario TOML (and the model file it names, relative to the scenario)
and poses the problem without any toparm code:

- the planar n-link arm of the model file, in relative joint angles q (link i's absolute
  angle is q_1 + ... + q_i), its dynamics derived here from the Lagrangian in absolute
  geometry with CasADi's AD: kinetic energy sum 1/2 m |v_c|^2 + 1/2 I_c w^2 per link
  (I_c = inertia_about_joint_kgm2 - m com_m^2, the centre of mass com_m along the link),
  the tip load a point mass at the last link's tip plus inertia_kgm2 turning with the
  last link, the potential of gravity_mps2; M(q) q'' = u - bias(q, q') - b q';
- |u_i| <= torque_limit_Nm;
- lo + buffer <= q_i <= hi - buffer (position_limits_rad, buffer = --limit-buffer,
  default 1e-4 rad, the margin toparm keeps inside a limit) at every mesh node AND every
  RK4 substep end;
- rest to rest, from the scenario's start (default q = 0) to its goal;
- every link capsule (segment joint to joint, radius radius_m) keeps clearance_margin_m
  from every disc obstacle (shape = "circle"), at every node and substep end, through a
  separating direction per sample, link and disc: the distance from the centre c to the
  segment [a, b] is at least R iff some unit n has n.(c - a) >= R and n.(c - b) >= R
  (exact and smooth; R = disc radius + capsule radius + margin);
- minimum final time T.

Multiple shooting on N uniform intervals, one constant torque per interval, S RK4
substeps per interval, free T. Piecewise-constant torques on a uniform mesh put T
slightly ABOVE the continuous optimum; it falls towards it as N grows.

The initial guess: --guess FILE, a toparm trajectory CSV (its `plan` rows interpolated
onto the mesh, T from its last t_s), or the straight joint-space line with a smooth time
law and a crude T (torques by inverse dynamics, clipped). --coarse-n M solves first on M
intervals and warm-starts the fine solve from that solution.

The solution is checked a posteriori: its piecewise-constant torques integrated by RK4
with dt <= 1e-5 s, the largest excursion beyond the buffered and the true limits, the
terminal state error, the exact clearance on that grid, and per joint the time spans
where q is within 1e-6 rad of its buffered limit (riding the limit).

Speed: the exact Hessian of the symbolic M^-1 dominates (arm3_optimal_free, N = 200,
from toparm's trajectory: 41 IPOPT iterations, 18 s on one idle core; N = 400 and 800
and the disc scenarios take several minutes).

Usage: scripts/casadi_limits.py SCENARIO.toml [--n 400] [--substeps 2]
       [--limit-buffer 1e-4] [--guess TRAJECTORY.csv] [--coarse-n 80] [--margin M]
Prints one JSON object on stdout.
"""

import argparse
import csv
import json
import math
import os
import sys
import time

import casadi as ca
import numpy as np


# ---------------------------------------------------------------------------- inputs
# The angle syntax and the scenario reading are casadi_global.py's (the same folder).
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from casadi_global import parse_angle, read_scenario  # noqa: E402


class Arm:
    """The planar n-link arm of a toparm model file, its dynamics by AD of the Lagrangian."""

    def __init__(self, model):
        links = model["links"]
        self.n = n = len(links)
        if not 1 <= n <= 6:
            raise SystemExit(f"casadi_limits.py: {n} links (1..6 supported)")
        g = [float(x) for x in model.get("gravity_mps2", [0.0, 0.0])]
        self.l = [float(l["length_m"]) for l in links]
        self.umax = np.array([float(l["torque_limit_Nm"]) for l in links])
        self.radius = [float(l.get("radius_m", 0.0)) for l in links]
        self.friction = [float(l.get("viscous_friction_Nms", 0.0)) for l in links]
        self.limits = [
            [float(x) for x in l.get("position_limits_rad", [-math.inf, math.inf])] for l in links
        ]
        for i, l in enumerate(links[:-1]):
            if "tip_load" in l:
                raise SystemExit(f"casadi_limits.py: a tip_load on link {i + 1}, not the last")
        load = links[-1].get("tip_load", {})
        m_load = float(load.get("mass_kg", 0.0))
        j_load = float(load.get("inertia_kgm2", 0.0))

        q = ca.SX.sym("q", n)
        qd = ca.SX.sym("qd", n)
        u = ca.SX.sym("u", n)
        # absolute angles and their rates
        th = [ca.sum1(q[:i + 1]) for i in range(n)]
        w = [ca.sum1(qd[:i + 1]) for i in range(n)]
        K = 0
        P = 0
        base = ca.SX.zeros(2)
        for i, l in enumerate(links):
            m = float(l["mass_kg"])
            r = float(l["com_m"])
            Ic = float(l["inertia_about_joint_kgm2"]) - m * r * r
            e = ca.vertcat(ca.cos(th[i]), ca.sin(th[i]))
            pc = base + r * e
            vc = ca.jtimes(pc, q, qd)
            K += 0.5 * m * ca.dot(vc, vc) + 0.5 * Ic * w[i] ** 2
            P += -m * (g[0] * pc[0] + g[1] * pc[1])
            base = base + self.l[i] * e
        if m_load or j_load:
            vt = ca.jtimes(base, q, qd)
            K += 0.5 * m_load * ca.dot(vt, vt) + 0.5 * j_load * w[-1] ** 2
            P += -m_load * (g[0] * base[0] + g[1] * base[1])
        p = ca.gradient(K, qd)  # = M(q) qd
        M = ca.jacobian(p, qd)
        # d/dt (dK/dqd) = M qdd + (dp/dq) qd; Lagrange: that - dK/dq + dP/dq = u - b qd
        bias = ca.mtimes(ca.jacobian(p, q), qd) - ca.gradient(K, q) + ca.gradient(P, q)
        rhs = u - bias - ca.vertcat(*self.friction) * qd
        qdd = ca.solve(M, rhs)
        x = ca.vertcat(q, qd)
        self.f = ca.Function("f", [x, u], [ca.vertcat(qd, qdd)])
        self.M = ca.Function("M", [q], [M])
        qdd_s = ca.SX.sym("qdd", n)
        self.invdyn = ca.Function("invdyn", [q, qd, qdd_s],
                                  [ca.mtimes(M, qdd_s) + bias + ca.vertcat(*self.friction) * qd])
        # joint positions: base, joint 2, ..., tip
        pts = [ca.SX.zeros(2)]
        for i in range(n):
            pts.append(pts[-1] + self.l[i] * ca.vertcat(ca.cos(th[i]), ca.sin(th[i])))
        self.joints = ca.Function("joints", [q], [ca.horzcat(*pts)])  # 2 x (n+1)


def load_scenario(path):
    sc, model = read_scenario(path)
    arm = Arm(model)
    start = [parse_angle(v) for v in sc.get("start", {}).get("q_rad", [0.0] * arm.n)]
    goal = [parse_angle(v) for v in sc["goal"]["q_rad"]]
    if len(start) != arm.n or len(goal) != arm.n:
        raise SystemExit("casadi_limits.py: start/goal length differs from the link count")
    margin = float(sc.get("clearance_margin_m", 0.0))
    discs = []
    for o in sc.get("obstacles", []):
        if o.get("shape") != "circle":
            raise SystemExit(f"casadi_limits.py: obstacle shape {o.get('shape')!r} is not "
                             "supported (only shape = \"circle\")")
        discs.append(([float(c) for c in o["center_m"]], float(o["radius_m"])))
    return dict(arm=arm, start=start, goal=goal, margin=margin, discs=discs,
                name=sc.get("name", os.path.basename(path)))


# ------------------------------------------------------------------------- the NLP
def rk4_steps(f, x, u, h, steps):
    """The states after each of `steps` RK4 steps of length h / steps."""
    dt = h / steps
    out = []
    for _ in range(steps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * dt * k1, u)
        k3 = f(x + 0.5 * dt * k2, u)
        k4 = f(x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return out


class Transcription:
    def __init__(self, prob, n_int, substeps, buffer, warm=False, t_max=10.0, max_iter=3000):
        arm = self.arm = prob["arm"]
        self.prob, self.N, self.S, self.buffer = prob, n_int, substeps, buffer
        nq, nx = arm.n, 2 * arm.n
        self.discs, self.margin = prob["discs"], prob["margin"]
        self.npair = arm.n * len(self.discs)  # separating directions per sample
        x = ca.SX.sym("x", nx)
        v = ca.SX.sym("v", nq)
        h = ca.SX.sym("h")
        xs = rk4_steps(arm.f, x, v * arm.umax, h, substeps)
        self.F = ca.Function("F", [x, v, h], [xs[-1], ca.horzcat(*xs)])  # nx, nx x S
        # clearance rows at a configuration with its separating angles
        q = ca.SX.sym("q", nq)
        ang = ca.SX.sym("ang", max(self.npair, 1))
        J = arm.joints(q)
        rows = []
        for i in range(nq):
            for d, (c, R) in enumerate(self.discs):
                a_ = ang[i * len(self.discs) + d]
                nvec = ca.vertcat(ca.cos(a_), ca.sin(a_))
                need = R + arm.radius[i] + self.margin
                for p in (J[:, i], J[:, i + 1]):
                    rows.append(ca.dot(nvec, ca.DM(c) - p) - need)
        self.nrows = len(rows)
        self.C = ca.Function("C", [q, ang], [ca.vertcat(*rows) if rows else ca.SX(0, 1)])

        N, S = n_int, substeps
        T = ca.MX.sym("T")
        X = ca.MX.sym("X", nx, N + 1)
        V = ca.MX.sym("V", nq, N)
        A = ca.MX.sym("A", self.npair, N * S) if self.npair else ca.MX(0, 0)
        Fm = self.F.map(N)
        xend, xall = Fm(X[:, :N], V, ca.repmat(T / N, 1, N))
        g = [ca.vec(xend - X[:, 1:])]
        lbg = [np.zeros(nx * N)]
        ubg = [np.zeros(nx * N)]
        lo = np.array([l[0] for l in arm.limits]) + buffer
        hi = np.array([l[1] for l in arm.limits]) - buffer
        self.lo, self.hi = lo, hi
        # the interior substep ends (the last substep's end is the next node, bounded
        # through the node's bounds); xall's columns: interval k's S substep ends
        if S > 1:
            idx = [k * S + j for k in range(N) for j in range(S - 1)]
            qin = xall[:nq, idx]
            fin = np.isfinite(lo) | np.isfinite(hi)
            if fin.any():
                rows_q = [i for i in range(nq) if fin[i]]
                g.append(ca.vec(qin[rows_q, :]))
                lbg.append(np.tile(lo[rows_q], len(idx)))
                ubg.append(np.tile(hi[rows_q], len(idx)))
        if self.nrows:
            # every substep end: the S ends of interval k (the last one is node k+1)
            Cm = self.C.map(N * S)
            g.append(ca.vec(Cm(xall[:nq, :], A)))
            lbg.append(np.zeros(self.nrows * N * S))
            ubg.append(np.full(self.nrows * N * S, np.inf))
        z = ca.vertcat(T, ca.vec(X), ca.vec(V), ca.vec(A) if self.npair else ca.MX(0, 1))
        self.nz = z.shape[0]
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": max_iter, "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-8,
            "ipopt.constr_viol_tol": 1e-10, "ipopt.acceptable_iter": 50,
        }
        if warm:
            # from a near-optimal start: a small monotone barrier, the start barely pushed
            # off its bounds (it may ride a joint limit), so the solve stays near it
            opts.update({"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-5,
                         "ipopt.bound_push": 1e-9, "ipopt.bound_frac": 1e-9})
        self.solver = ca.nlpsol("S", "ipopt", {"x": z, "f": T, "g": ca.vertcat(*g)}, opts)
        lbx = np.full(self.nz, -np.inf)
        ubx = np.full(self.nz, np.inf)
        lbx[0], ubx[0] = 1e-3, t_max
        ix = lambda k: 1 + nx * k
        for k in range(N + 1):
            lbx[ix(k):ix(k) + nq] = lo
            ubx[ix(k):ix(k) + nq] = hi
        x0 = np.array(prob["start"] + [0.0] * nq)
        x1 = np.array(prob["goal"] + [0.0] * nq)
        lbx[ix(0):ix(0) + nx] = ubx[ix(0):ix(0) + nx] = x0
        lbx[ix(N):ix(N) + nx] = ubx[ix(N):ix(N) + nx] = x1
        iv = ix(N + 1)
        lbx[iv:iv + nq * N] = -1.0
        ubx[iv:iv + nq * N] = 1.0
        self.lbx, self.ubx = lbx, ubx
        for name, x_ in (("start", x0), ("goal", x1)):
            if np.any(x_[:nq] < lo) or np.any(x_[:nq] > hi):
                raise SystemExit(f"casadi_limits.py: the {name} lies outside the buffered limits")

    def unpack(self, z):
        N, nq = self.N, self.arm.n
        nx = 2 * nq
        T = float(z[0])
        X = np.array(z[1:1 + nx * (N + 1)]).reshape(N + 1, nx).T
        i = 1 + nx * (N + 1)
        V = np.array(z[i:i + nq * N]).reshape(N, nq).T
        return T, X, V

    def angles_for(self, T, X, V):
        """A separating direction per sample, link and disc: from the link's nearest point
        to the disc's centre."""
        if not self.npair:
            return None
        _, xall = self.F.map(self.N)(X[:, :self.N], V, np.full((1, self.N), T / self.N))
        xall = np.array(xall)
        A = np.zeros((self.npair, xall.shape[1]))
        for s in range(xall.shape[1]):
            J = np.array(self.arm.joints(xall[:self.arm.n, s]))
            for i in range(self.arm.n):
                a, b = J[:, i], J[:, i + 1]
                for d, (c, R) in enumerate(self.discs):
                    c = np.array(c)
                    ab = b - a
                    t = np.clip(np.dot(c - a, ab) / max(np.dot(ab, ab), 1e-300), 0, 1)
                    dv = c - (a + t * ab)
                    A[i * len(self.discs) + d, s] = math.atan2(dv[1], dv[0])
        return A

    def solve(self, T, X, V):
        A = self.angles_for(T, X, V)
        parts = [np.array([T]), X.T.reshape(-1), V.T.reshape(-1)]
        if self.npair:
            parts.append(A.T.reshape(-1))
        z0 = np.clip(np.concatenate(parts), self.lbx, self.ubx)
        t0 = time.time()
        r = self.solver(x0=z0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        dt = time.time() - t0
        st = self.solver.stats()
        z = np.array(r["x"]).reshape(-1)
        g = np.array(r["g"]).reshape(-1)
        viol = float(max(0.0, np.max(np.maximum(self.lbg - g, g - self.ubg)))) if g.size else 0.0
        Tn, Xn, Vn = self.unpack(z)
        return dict(T=Tn, X=Xn, V=Vn, status=st["return_status"], iters=st["iter_count"],
                    viol=viol, solve_s=dt)


# ------------------------------------------------------------------------- guesses
def naive_guess(prob, N):
    """The straight joint-space line with the smooth rest-to-rest law 3 s^2 - 2 s^3; T
    from a crude bound (each joint alone, bang-bang with its diagonal inertia at the
    start, times 1.5); torques by inverse dynamics, clipped."""
    arm = prob["arm"]
    q0, q1 = np.array(prob["start"]), np.array(prob["goal"])
    Md = np.diag(np.array(arm.M(q0)))
    T = 1.5 * max(2.0 * math.sqrt(abs(q1[i] - q0[i]) * Md[i] / arm.umax[i]) for i in range(arm.n))
    T = max(T, 0.05)
    tau = np.linspace(0, 1, N + 1)
    s, ds = 3 * tau ** 2 - 2 * tau ** 3, (6 * tau - 6 * tau ** 2) / T
    X = np.vstack([q0[:, None] + (q1 - q0)[:, None] * s, (q1 - q0)[:, None] * ds])
    return T, X, inv_dyn_torques(arm, T, X)


def inv_dyn_torques(arm, T, X):
    N = X.shape[1] - 1
    nq = arm.n
    h = T / N
    V = np.zeros((nq, N))
    for k in range(N):
        qdd = (X[nq:, k + 1] - X[nq:, k]) / h
        qm, qdm = 0.5 * (X[:nq, k] + X[:nq, k + 1]), 0.5 * (X[nq:, k] + X[nq:, k + 1])
        u = np.array(arm.invdyn(qm, qdm, qdd)).reshape(-1)
        V[:, k] = np.clip(u / arm.umax, -1, 1)
    return V


def read_csv_guess(path, nq):
    """t, q (nq x m), qd, u from a toparm trajectory CSV's `plan` rows."""
    rows = []
    with open(path, newline="") as f:
        rd = csv.DictReader(f)
        for r in rd:
            if r["source"] == "plan":
                rows.append(r)
    if not rows:
        raise SystemExit(f"casadi_limits.py: no `plan` rows in {path}")
    t = np.array([float(r["t_s"]) for r in rows])
    q = np.array([[float(r[f"q{i + 1}_rad"]) for r in rows] for i in range(nq)])
    qd = np.array([[float(r[f"q{i + 1}_dot_rad_s"]) for r in rows] for i in range(nq)])
    u = np.array([[float(r[f"u{i + 1}_Nm"]) for r in rows] for i in range(nq)])
    return t, q, qd, u


def guess_from_samples(arm, N, t, q, qd, u, T=None):
    """Nodes by linear interpolation of q, qd; each interval's torque the sample torque at
    its midpoint (the sample's torque holds until the next sample)."""
    T = float(t[-1]) if T is None else T
    tg = np.linspace(0, T, N + 1) * (t[-1] / T)
    X = np.vstack([np.interp(tg, t, q[i]) for i in range(arm.n)] +
                  [np.interp(tg, t, qd[i]) for i in range(arm.n)])
    tm = 0.5 * (tg[:-1] + tg[1:])
    j = np.clip(np.searchsorted(t, tm, side="right") - 1, 0, len(t) - 1)
    V = np.clip(u[:, j] / arm.umax[:, None], -1, 1)
    return T, X, V


# ---------------------------------------------------------------------- verification
def verify(prob, trn, sol, dt_max=1e-5):
    """Integrate the piecewise-constant torques with RK4 steps of at most dt_max; the
    limit excursions, the terminal error, the exact clearance and the limit-riding spans."""
    arm = prob["arm"]
    nq = arm.n
    T, V = sol["T"], sol["V"]
    N = V.shape[1]
    h = T / N
    m = max(1, math.ceil(h / dt_max - 1e-9))
    x = ca.SX.sym("x", 2 * nq)
    v = ca.SX.sym("v", nq)
    xs = rk4_steps(arm.f, x, v * arm.umax, h, m)
    G = ca.Function("G", [x, v], [ca.horzcat(*xs)])
    xk = np.array(prob["start"] + [0.0] * nq, dtype=float)
    traj = [xk[:, None]]
    for k in range(N):
        out = np.array(G(xk, V[:, k]))
        traj.append(out)
        xk = out[:, -1]
    traj = np.hstack(traj)
    tt = np.linspace(0, T, N * m + 1)
    Q = traj[:nq]
    lo_t = np.array([l[0] for l in arm.limits])
    hi_t = np.array([l[1] for l in arm.limits])
    b = trn.buffer
    exc_buf = np.maximum(lo_t[:, None] + b - Q, Q - (hi_t[:, None] - b))
    exc_true = np.maximum(lo_t[:, None] - Q, Q - hi_t[:, None])
    goal = np.array(prob["goal"] + [0.0] * nq)
    term = float(np.max(np.abs(traj[:, -1] - goal)))
    riding = {}
    for i in range(nq):
        info = []
        for side, lim in (("lo", lo_t[i] + b), ("hi", hi_t[i] - b)):
            if not np.isfinite(lim):
                continue
            near = np.abs(Q[i] - lim) <= 1e-6
            if not near.any():
                continue
            # contiguous runs of the fine grid within 1e-6 rad of the buffered limit
            d = np.diff(np.concatenate([[0], near.astype(int), [0]]))
            s0, e0 = np.where(d == 1)[0], np.where(d == -1)[0] - 1
            longest = int(np.argmax(tt[e0] - tt[s0]))
            info.append(dict(
                side=side, limit_rad=float(lim),
                first_s=float(tt[s0[0]]), last_s=float(tt[e0[-1]]),
                time_within_s=float(near.sum() * (h / m)), runs=int(len(s0)),
                longest_run_s=[float(tt[s0[longest]]), float(tt[e0[longest]])],
                max_excursion_rad=float(np.max((Q[i] - lim) * (1 if side == "hi" else -1)))))
        riding[f"q{i + 1}"] = info
    out = dict(
        dt_s=h / m,
        max_joint_limit_excursion_fine=dict(
            beyond_buffered_rad=float(max(0.0, exc_buf.max())),
            beyond_true_rad=float(max(0.0, exc_true.max())),
            per_joint_beyond_buffered_rad=[float(max(0.0, e)) for e in exc_buf.max(axis=1)],
        ),
        terminal_error_fine=term,
        riding=riding,
    )
    if prob["discs"]:
        minc = math.inf
        K = Q.shape[1]
        Jm = np.array(arm.joints.map(K)(Q))  # 2 x ((n+1) K), blocks of n+1 columns
        Jm = Jm.reshape(2, K, nq + 1)
        per_pair = []
        for i in range(nq):
            a, bb = Jm[:, :, i], Jm[:, :, i + 1]
            ab = bb - a
            l2 = np.maximum(np.sum(ab * ab, axis=0), 1e-300)
            for c, R in prob["discs"]:
                c = np.array(c)[:, None]
                t = np.clip(np.sum((c - a) * ab, axis=0) / l2, 0, 1)
                dd = np.hypot(*(c - a - t * ab))
                clr = dd - R - arm.radius[i]
                per_pair.append(float(clr.min()))
                minc = min(minc, float(clr.min()))
        out["min_clearance_fine"] = minc
        out["clearance_margin_m"] = prob["margin"]
        out["min_clearance_per_link_disc"] = per_pair
    return out


def mesh_riding(trn, sol):
    """Per joint, the first and last mesh sample (node or substep end) within 1e-6 rad of
    its buffered limit, and how many samples are."""
    arm, N, S = trn.arm, trn.N, trn.S
    T, X, V = sol["T"], sol["X"], sol["V"]
    _, xall = trn.F.map(N)(X[:, :N], V, np.full((1, N), T / N))
    xall = np.hstack([X[:, :1], np.array(xall)])
    t = np.concatenate([[0.0], (np.arange(N * S) + 1) * T / (N * S)])
    out = {}
    for i in range(arm.n):
        near = (np.abs(xall[i] - trn.lo[i]) <= 1e-6) | (np.abs(xall[i] - trn.hi[i]) <= 1e-6)
        out[f"q{i + 1}"] = (dict(t0_s=float(t[near][0]), t1_s=float(t[near][-1]),
                                 samples=int(near.sum())) if near.any() else None)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--n", type=int, default=400, help="mesh intervals")
    ap.add_argument("--substeps", type=int, default=2, help="RK4 substeps per interval")
    ap.add_argument("--limit-buffer", type=float, default=1e-4,
                    help="rad kept inside every joint position limit (toparm: 1e-4)")
    ap.add_argument("--guess", help="a toparm trajectory CSV (its `plan` rows)")
    ap.add_argument("--coarse-n", type=int, default=0,
                    help="first solve on this many intervals (e.g. 80), warm-start the fine one")
    ap.add_argument("--max-iter", type=int, default=3000)
    ap.add_argument("--margin", type=float,
                    help="clearance margin (m) instead of the scenario's clearance_margin_m, "
                         "e.g. the margin plus toparm's contact_buffer_m (1e-4)")
    a = ap.parse_args()
    t_all = time.time()
    prob = load_scenario(a.scenario)
    if a.margin is not None:
        prob["margin"] = a.margin
    arm = prob["arm"]
    stages = []

    def first_guess(N):
        if a.guess:
            return guess_from_samples(arm, N, *read_csv_guess(a.guess, arm.n))
        return naive_guess(prob, N)

    warm = bool(a.guess)
    if a.coarse_n:
        tc = Transcription(prob, a.coarse_n, a.substeps, a.limit_buffer, warm=warm,
                           max_iter=a.max_iter)
        rc = tc.solve(*first_guess(a.coarse_n))
        stages.append(dict(N=a.coarse_n, T=rc["T"], status=rc["status"], iters=rc["iters"],
                           solve_s=rc["solve_s"]))
        # the coarse solution as samples: nodes, and each interval's torque held
        tcs = np.linspace(0, rc["T"], a.coarse_n + 1)
        Uc = np.hstack([rc["V"], rc["V"][:, -1:]]) * arm.umax[:, None]
        guess = guess_from_samples(arm, a.n, tcs, rc["X"][:arm.n], rc["X"][arm.n:], Uc)
        warm = True
    else:
        guess = first_guess(a.n)
    tr = Transcription(prob, a.n, a.substeps, a.limit_buffer, warm=warm, max_iter=a.max_iter)
    r = tr.solve(*guess)
    ver = verify(prob, tr, r)
    out = {
        "scenario": prob["name"],
        "N": a.n, "S": a.substeps,
        "limit_buffer_rad": a.limit_buffer,
        "guess": a.guess or "naive (straight joint-space line)",
        "T": r["T"],
        "ipopt_status": r["status"],
        "iterations": r["iters"],
        "constraint_violation": r["viol"],
        "solve_s": r["solve_s"],
        "coarse": stages[0] if stages else None,
        "max_joint_limit_excursion_fine": ver["max_joint_limit_excursion_fine"],
        "terminal_error_fine": ver["terminal_error_fine"],
        "fine_dt_s": ver["dt_s"],
        "riding": ver["riding"],
        "riding_mesh_samples": mesh_riding(tr, r),
        "torques_Nm": (r["V"] * arm.umax[:, None]).T.tolist(),
        "time_s": time.time() - t_all,
    }
    if prob["discs"]:
        out["min_clearance_fine"] = ver["min_clearance_fine"]
        out["clearance_margin_m"] = ver["clearance_margin_m"]
        out["min_clearance_per_link_disc"] = ver["min_clearance_per_link_disc"]
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""The comparison of tests/independent.rs without cargo: `toparm global FILE --json`
against scripts/casadi_global.py on every scenario file of a folder.

Usage: scripts/independent_compare.py LAYOUTS_DIR --toparm BIN [--casadi-cache DIR]
       [--out results.jsonl] [-- extra casadi_global.py arguments]

With --casadi-cache, reports DIR/NAME.json are read where present and written where
not (the same cache as TOPARM_CASADI_CACHE in the test).
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
TOLERANCE = 5e-5  # as tests/independent.rs


def first_json(text):
    return json.loads(text[text.index("{"):])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("layouts")
    ap.add_argument("--toparm", required=True)
    ap.add_argument("--casadi-cache")
    ap.add_argument("--out")
    ap.add_argument("extra", nargs="*")
    a = ap.parse_args()
    files = sorted(glob.glob(os.path.join(a.layouts, "*.toml")))
    out = open(a.out, "w") if a.out else None
    rec = tempfile.mkdtemp(prefix="toparm-independent-")
    worst, failures = None, []
    print(f"{'layout':<20} {'toparm T':>12} {'CasADi T':>12} {'gap':>10} {'buffer':>9} {'net gap':>10}  psi_b(t) psi_b(c)  toparm wall")
    for f in files:
        name = os.path.basename(f)[:-5]
        t0 = time.time()
        p = subprocess.run([a.toparm, "global", f, "--json", "--engines", "reference", "--out", rec],
                           capture_output=True, text=True)
        wall = time.time() - t0
        plan = first_json(p.stdout)
        cache = os.path.join(a.casadi_cache, name + ".json") if a.casadi_cache else None
        if cache and os.path.exists(cache):
            ind = json.load(open(cache))
        else:
            c = subprocess.run([sys.executable, os.path.join(HERE, "casadi_global.py"), f] + a.extra,
                               capture_output=True, text=True, check=True)
            ind = first_json(c.stdout)
            if cache:
                open(cache, "w").write(c.stdout)
        tt, tc = plan.get("T"), ind.get("T")
        gap = (tt / tc - 1.0) if tt and tc else (float("inf") if tc and not tt else None)
        ref = plan.get("refinement") or {}
        # the contact buffer's first-order cost (as tests/independent.rs)
        buf = max(0.0, (ref.get("planned_margin_m") or 0.0) - (ind.get("margin_m") or 0.0))
        lam = sum(c.get("multiplier") or 0.0 for c in ref.get("contacts") or [])
        buffer_rel = lam * buf / tc if tc else 0.0
        net = None if gap is None else gap - buffer_rel
        gt = (ref.get("goal") or plan.get("goal") or [None, None])[1]
        gc = (ind.get("goal") or [None, None])[1]
        fmt = lambda v: "none" if v is None else f"{v:.7f}"
        print(f"{name:<20} {fmt(tt):>12} {fmt(tc):>12} {'-' if gap is None else f'{gap:+.2e}':>10} {buffer_rel:9.2e} {'-' if net is None else f'{net:+.2e}':>10}  "
              f"{'-' if gt is None else f'{gt:+.3f}'} {'-' if gc is None else f'{gc:+.3f}'}  {wall:.1f} s")
        if out:
            out.write(json.dumps(dict(
                layout=name, toparm_T=tt, casadi_T=tc, gap=gap, buffer_rel=buffer_rel, net_gap=net, toparm_wall_s=wall,
                toparm_goal=ref.get("goal"), toparm_structure=ref.get("structure"),
                toparm_contacts=ref.get("contacts"), toparm_seeds=ref.get("seeds"),
                toparm_exact=ref.get("exact"), toparm_T_search=plan.get("T_search"),
                toparm_candidates=[dict(goal=c.get("goal"), verdict=c.get("verdict"), bounds=c.get("bounds"),
                                        T_local=(c.get("optimised") or {}).get("T"))
                                   for c in plan.get("candidates", [])],
                toparm_error=plan.get("error"), toparm_refinement_error=plan.get("refinement_error"),
                casadi={k: v for k, v in ind.items() if k not in ("torques", "fractions")})) + "\n")
            out.flush()
        if gap is not None:
            if worst is None or gap > worst[0]:
                worst = (gap, name, net)
            if net > TOLERANCE:
                failures.append(f"{name}: {gap:+.3e} ({net:+.3e} net of the buffer)")
    if worst:
        print(f"worst gap (toparm T / CasADi T - 1): {worst[0]:+.3e} on {worst[1]} ({worst[2]:+.3e} net of the buffer)")
    if failures:
        print(f"FAIL: slower than the independent optimum by more than {TOLERANCE:e} on: " + ", ".join(failures))
        sys.exit(1)


if __name__ == "__main__":
    main()

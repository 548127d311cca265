#!/usr/bin/env python3
"""Compares two `toparm suite` outputs (suite.json): every scenario must have the same
plan, verdict, T to the bit, refinement structure, mesh size N and direct T. Exits 1
naming each difference, and also when a compared field is absent from every scenario of
both (the format moved under the script: nothing would be compared).

    scripts/compare_suites.py out1/suite.json out16/suite.json
    scripts/compare_suites.py before/suite.json after/suite.json --exact-rel 1e-9 --direct-rel 1e-7

With the tolerances, T may differ by that much relative (an exact or certified plan, a
plan of the direct solution's torques), N and the direct T are not compared (a speed
change may stop the mesh refinement earlier), and the worst change of T is printed.
"""
import argparse
import json
import sys


def decided(path):
    """scenario -> what its plan decided, from one suite.json."""
    with open(path) as f:
        rows = json.load(f)["scenarios"]
    out = {}
    for r in rows:
        ref = r.get("refinement") or {}
        # Python's float repr round-trips, so equal strings are equal bits.
        out[r["scenario"]] = {
            "plan": r.get("plan"),
            "passed": r.get("passed"),
            "T": repr(r.get("T")),
            "structure": ref.get("structure"),
            "N": ref.get("N"),
            "T_direct": repr(ref.get("T_direct")),
        }
    return out


def t_change(x, y, plan, exact_rel, direct_rel):
    """Whether T moved by more than the tolerance of the plan's kind; its relative change."""
    if x == y:
        return False, 0.0
    if x in ("None", None) or y in ("None", None):
        return True, float("inf")
    rel = abs(float(y) - float(x)) / abs(float(x))
    direct = plan is not None and " direct " in f" {plan} "
    return rel > (direct_rel if direct else exact_rel), rel


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--exact-rel", type=float)
    ap.add_argument("--direct-rel", type=float)
    o = ap.parse_args()
    tolerant = o.exact_rel is not None or o.direct_rel is not None
    exact_rel = o.exact_rel if o.exact_rel is not None else 0.0
    direct_rel = o.direct_rel if o.direct_rel is not None else 0.0
    a, b = decided(o.a), decided(o.b)
    diffs = []
    worst = 0.0
    for key in next(iter(a.values()), {}):
        if all(v[key] in (None, "None") for v in list(a.values()) + list(b.values())):
            diffs.append(f"field {key}: absent from every scenario of both suites")
    for name in sorted(set(a) | set(b)):
        if name not in a or name not in b:
            diffs.append(f"{name}: in only one of the two suites")
            continue
        for key in a[name]:
            x, y = a[name][key], b[name][key]
            if tolerant and key in ("N", "T_direct"):
                continue
            if tolerant and key == "T":
                moved, rel = t_change(x, y, a[name]["plan"], exact_rel, direct_rel)
                worst = max(worst, rel)
                if moved:
                    diffs.append(f"{name}: T {x} vs {y} ({rel:.1e} relative)")
                continue
            if x != y:
                diffs.append(f"{name}: {key} {x} vs {y}")
    for d in diffs:
        print(d)
    if tolerant:
        print(f"worst relative change of T: {worst:.1e}")
    print(f"{len(a)} scenarios compared, {len(diffs)} differences")
    sys.exit(1 if diffs else 0)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Compares two `toparm suite` outputs (suite.json): every scenario must have the same
plan, T to the bit, refinement structure and mesh size N. Exits 1 naming each difference.

    scripts/compare_suites.py out1/suite.json out16/suite.json
"""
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
            "T": repr(r.get("t_final")),
            "structure": ref.get("structure"),
            "N": ref.get("intervals"),
        }
    return out


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    a, b = decided(sys.argv[1]), decided(sys.argv[2])
    diffs = []
    for name in sorted(set(a) | set(b)):
        if name not in a or name not in b:
            diffs.append(f"{name}: in only one of the two suites")
            continue
        for key in a[name]:
            if a[name][key] != b[name][key]:
                diffs.append(f"{name}: {key} {a[name][key]} vs {b[name][key]}")
    for d in diffs:
        print(d)
    print(f"{len(a)} scenarios compared, {len(diffs)} differences")
    sys.exit(1 if diffs else 0)


if __name__ == "__main__":
    main()

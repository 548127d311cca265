#!/usr/bin/env python3
"""Wall time of `toparm global SCENARIO --json` for two builds, interleaved.

    scripts/time_global.py BEFORE AFTER SCENARIO... [--runs 3] [--out DIR]

Runs each scenario with each build `--runs` times, alternating the builds, and prints the
median wall time of each (s), T of each and their relative difference. T is read from the
JSON (`T`, or the failure's exit code where there is no plan). Both builds write their
recordings into DIR (a temporary folder by default).
"""
import argparse, json, statistics, subprocess, sys, tempfile, time

def run(binary, scenario, out):
    t0 = time.perf_counter()
    p = subprocess.run([binary, "global", scenario, "--json", "--out", out],
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    try:
        t = json.loads(p.stdout).get("T")
    except json.JSONDecodeError:
        t = None
    return wall, t, p.returncode

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("before"); ap.add_argument("after"); ap.add_argument("scenarios", nargs="+")
    ap.add_argument("--runs", type=int, default=3); ap.add_argument("--out")
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp()
    print("| scenario | before (s) | after (s) | T before (s) | T after (s) | rel. change | exit |")
    print("|---|---|---|---|---|---|---|")
    worst = 0.0
    for s in a.scenarios:
        walls = {0: [], 1: []}; ts = {}; rcs = {}
        for _ in range(a.runs):
            for k, b in enumerate((a.before, a.after)):
                w, t, rc = run(b, s, out)
                walls[k].append(w); ts[k] = t; rcs[k] = rc
        rel = abs(ts[1] - ts[0]) / ts[0] if ts[0] and ts[1] else float("nan")
        if rel == rel: worst = max(worst, rel)
        name = s.rsplit("/", 1)[-1].removesuffix(".toml")
        print(f"| {name} | {statistics.median(walls[0]):.2f} | {statistics.median(walls[1]):.2f} "
              f"| {ts[0]} | {ts[1]} | {rel:.1e} | {rcs[0]}/{rcs[1]} |", flush=True)
    print(f"worst relative change of T: {worst:.2e}")

if __name__ == "__main__":
    sys.exit(main())

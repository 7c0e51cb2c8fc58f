#!/usr/bin/env python3
"""The growth of a tick's cost with the fleet at constant density (issue 24): metro's
construction over k × k tiles of the default city (20 UAVs, their tasks, traffic and pads per
tile; k = 7 is `scenarios/metro.toml`), each run inproc, one episode per size (CoordField
unless `--algorithm` says otherwise). Prints a table of the median wall time per tick, its
split into the agents' decisions, the planner's re-plans and the rest (the world and the
loop), and the exponent of a least-squares fit of log(tick) against log(N).

    python3 scripts/scale_sweep.py [--tiles 2,3,4,5,6,7] [--duration 60] [--seed 1]
                                   [--algorithm coordfield] [--out DIR]

A benchmark, not a test: the figures are this machine's, at the time it ran. Needs a release
build (`target/release/coordfield`, or the binary in $COORDFIELD).
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

BIN = os.environ.get("COORDFIELD", "target/release/coordfield")


def fit(xs, ys):
    lx, ly = [math.log(x) for x in xs], [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    sxx = sum((a - mx) ** 2 for a in lx)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sxx if sxx > 0 else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tiles", default="2,3,4,5,6,7")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--algorithm", default="coordfield")
    ap.add_argument("--out", default=None, help="keep the scenarios and runs here")
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="cf-scale-")
    os.makedirs(out, exist_ok=True)
    rows = []
    for k in [int(t) for t in a.tiles.split(",")]:
        sc = "scenarios/metro.toml" if k == 7 else os.path.join(out, f"metro-{k}x{k}.toml")
        if k != 7:
            env = {**os.environ, "COORDFIELD": BIN}
            subprocess.run([sys.executable, "scripts/make-scenarios.py", "--tiles", str(k), sc], check=True, env=env)
        cmd = [BIN, "run", "--mode", "inproc", "--scenario", sc, "--duration", str(a.duration), "--seed", str(a.seed),
               "--algorithm", a.algorithm, "--no-figures", "--json", "--out", os.path.join(out, f"run-{k}x{k}")]
        r = subprocess.run(["/usr/bin/time", "-f", "%M"] + cmd, capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
        s = json.loads(r.stdout)
        rss_mb = int(r.stderr.strip().splitlines()[-1]) / 1024
        n, ticks = s["uavs"], s["ticks"]
        tick_ms = s["tick_wall_us_p50"] / 1e3
        agents_ms = s["decision_us_mean"] * n / 1e3
        plan = (s["plan_ms_mean"], s["replans"])
        rows.append((k, n, ticks, s["wall_time_s"], tick_ms, agents_ms, rss_mb, a.duration / s["wall_time_s"], plan))
        print(f"  {k}x{k}: {n} UAVs, tick p50 {tick_ms:.1f} ms", file=sys.stderr)
    print(f"`COORDFIELD={BIN} python3 scripts/scale_sweep.py --tiles {a.tiles} --duration {a.duration:g}"
          f" --seed {a.seed} --algorithm {a.algorithm}`\n")
    print("| tiles | UAVs | ticks | wall (s) | sim s per wall s | tick p50 (ms) | agents (ms/tick, mean)"
          " | re-plans | planner (ms per re-plan) | world and loop (ms/tick) | max RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for k, n, ticks, wall, tick, ag, rss, ratio, (plan_ms, replans) in rows:
        print(f"| {k}x{k} | {n} | {ticks} | {wall:.1f} | {ratio:.2f} | {tick:.2f} | {ag:.2f} | {replans}"
              f" | {plan_ms:.1f} | {max(tick - ag - plan_ms * replans / ticks, 0):.2f} | {rss:.0f} |")
    if len(rows) >= 2:
        ns = [r[1] for r in rows]
        print(f"\nFitted exponent of the tick p50 against N: {fit(ns, [r[4] for r in rows]):.2f}"
              f" (agents: {fit(ns, [r[5] for r in rows]):.2f}); {len(rows)} sizes, N = {ns[0]}..{ns[-1]}.")
    return 0


if __name__ == "__main__":
    sys.exit(main())

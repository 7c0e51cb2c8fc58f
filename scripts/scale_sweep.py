#!/usr/bin/env python3
"""The growth of a tick's cost with the fleet at constant density (issue 24): metro's
construction over k × k tiles of the default city (20 UAVs, their tasks, traffic and pads per
tile; k = 7 is `scenarios/metro.toml`), each run inproc, one episode per size and algorithm
(CoordField unless `--algorithms` says otherwise). Prints a table per algorithm of the median
wall time per tick, its split into the agents' decisions, the planner's re-plans and the
rest (the world and the loop), and the exponents of least-squares fits of log(cost) against
log(N); with `--markdown`, writes that as a page with a log-log plot (SVG) beside it.

    python3 scripts/scale_sweep.py [--tiles 2,3,4,5,6,7] [--duration 60] [--seed 1]
        [--algorithms coordfield,cbba,hungarian] [--planner-duration S]
        [--out DIR] [--markdown PAGE.md]

`--planner-duration` shortens the episodes of the centralized planners (Hungarian, ACO, GWO,
WOA, A*), whose re-plans take seconds at hundreds of UAVs: their figure is the time per
re-plan, which a few re-plans measure.

A benchmark, not a test: the figures are this machine's, at the time it ran. Needs a release
build (`target/release/coordfield`, or the binary in $COORDFIELD).
"""
import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

BIN = os.environ.get("COORDFIELD", "target/release/coordfield")
PLANNERS = {"hungarian", "aco", "gwo", "woa", "astar"}


def fit(xs, ys):
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y > 0]
    if len(pts) < 2:
        return float("nan")
    mx, my = sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts)
    sxx = sum((a - mx) ** 2 for a, _ in pts)
    return sum((a - mx) * (b - my) for a, b in pts) / sxx if sxx > 0 else float("nan")


def run_one(k, alg, duration, seed, out):
    sc = "scenarios/metro.toml" if k == 7 else os.path.join(out, f"metro-{k}x{k}.toml")
    if k != 7 and not os.path.exists(sc):
        env = {**os.environ, "COORDFIELD": BIN}
        subprocess.run([sys.executable, "scripts/make-scenarios.py", "--tiles", str(k), sc], check=True, env=env)
    cmd = [BIN, "run", "--mode", "inproc", "--scenario", sc, "--duration", f"{duration:g}", "--seed", str(seed),
           "--algorithm", alg, "--no-figures", "--json", "--out", os.path.join(out, f"run-{alg}-{k}x{k}")]
    r = subprocess.run(["/usr/bin/time", "-f", "%M"] + cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
    s = json.loads(r.stdout)
    n, ticks = s["uavs"], s["ticks"]
    tick_ms = s["tick_wall_us_p50"] / 1e3
    mean_ms = s["tick_wall_us_mean"] / 1e3
    agents_ms = s["decision_us_mean"] * n / 1e3
    plan_ms, replans = s["plan_ms_mean"], s["replans"]
    planner_ms_tick = plan_ms * replans / ticks if ticks else 0.0
    return {
        "tiles": k, "uavs": n, "ticks": ticks, "wall_s": s["wall_time_s"], "tick_ms": tick_ms,
        "agents_ms": agents_ms, "decision_us": s["decision_us_mean"], "replans": replans, "plan_ms": plan_ms,
        "planner_ms_tick": planner_ms_tick, "mean_ms": mean_ms,
        "world_ms": max(mean_ms - agents_ms - planner_ms_tick, 0.0),
        "rss_mb": int(r.stderr.strip().splitlines()[-1]) / 1024, "ratio": duration / s["wall_time_s"],
        "duration": duration,
    }


def table(alg, rows):
    out = [f"### {alg}\n",
           "| tiles | UAVs | ticks | wall (s) | sim s per wall s | tick p50 (ms) | tick mean (ms) | agents (ms/tick)"
           " | per decision (µs) | re-plans | planner (ms per re-plan) | planner (ms/tick) | world and loop (ms/tick)"
           " | max RSS (MB) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['tiles']}x{r['tiles']} | {r['uavs']} | {r['ticks']} | {r['wall_s']:.1f} | {r['ratio']:.2f}"
                   f" | {r['tick_ms']:.2f} | {r['mean_ms']:.2f} | {r['agents_ms']:.2f} | {r['decision_us']:.1f} | {r['replans']}"
                   f" | {r['plan_ms']:.1f} | {r['planner_ms_tick']:.2f} | {r['world_ms']:.2f} | {r['rss_mb']:.0f} |")
    ns = [r["uavs"] for r in rows]
    parts = [f"tick p50 {fit(ns, [r['tick_ms'] for r in rows]):.2f}",
             f"tick mean {fit(ns, [r['mean_ms'] for r in rows]):.2f}",
             f"agents {fit(ns, [r['agents_ms'] for r in rows]):.2f}",
             f"world and loop {fit(ns, [r['world_ms'] for r in rows]):.2f}"]
    if any(r["replans"] for r in rows):
        parts.append(f"planner per re-plan {fit(ns, [r['plan_ms'] for r in rows if r['replans']]):.2f}")
    out.append(f"\nFitted exponents against N ({len(rows)} sizes, N = {ns[0]}..{ns[-1]}): " + "; ".join(parts) + ".\n")
    return "\n".join(out)


def svg(results, path):
    """A log-log plot of ms per tick against N: per algorithm, agents (solid), world and loop
    (dashed), planner per tick (dotted), with a slope-1 guide."""
    W, H, L, R, T, B = 760, 480, 70, 200, 30, 50
    pts = [(r["uavs"], v) for rows in results.values() for r in rows
           for v in (r["agents_ms"], r["world_ms"], r["planner_ms_tick"]) if v > 0]
    if not pts:
        return
    x0, x1 = math.log10(min(p[0] for p in pts)), math.log10(max(p[0] for p in pts))
    y0, y1 = math.floor(math.log10(min(p[1] for p in pts))), math.ceil(math.log10(max(p[1] for p in pts)))
    x1 = x1 if x1 > x0 else x0 + 1

    def X(n):
        return L + (math.log10(n) - x0) / (x1 - x0) * (W - L - R)

    def Y(v):
        return T + (y1 - math.log10(v)) / (y1 - y0) * (H - T - B)

    colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]
    s = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">',
         f'<rect width="{W}" height="{H}" fill="white"/>',
         f'<text x="{L}" y="18">wall time per tick (ms, log) against fleet size N (log), metro tiles</text>']
    for e in range(int(y0), int(y1) + 1):
        y = Y(10 ** e)
        s.append(f'<line x1="{L}" x2="{W - R}" y1="{y:.1f}" y2="{y:.1f}" stroke="#ddd"/>')
        s.append(f'<text x="{L - 6}" y="{y + 4:.1f}" text-anchor="end">{10 ** e:g}</text>')
    ns = sorted({r["uavs"] for rows in results.values() for r in rows})
    for n in ns:
        s.append(f'<line x1="{X(n):.1f}" x2="{X(n):.1f}" y1="{T}" y2="{H - B}" stroke="#eee"/>')
        s.append(f'<text x="{X(n):.1f}" y="{H - B + 16}" text-anchor="middle">{n}</text>')
    s.append(f'<text x="{(L + W - R) / 2:.0f}" y="{H - 12}" text-anchor="middle">UAVs (N)</text>')
    # slope-1 guide through the first agents point
    first = next(iter(results.values()))[0]
    if first["agents_ms"] > 0:
        a, n_lo, n_hi = first["agents_ms"] / first["uavs"], ns[0], ns[-1]
        lo, hi = max(a * n_lo, 10 ** y0), min(a * n_hi, 10 ** y1)
        s.append(f'<line x1="{X(lo / a):.1f}" y1="{Y(lo):.1f}" x2="{X(hi / a):.1f}" y2="{Y(hi):.1f}" stroke="#999" '
                 f'stroke-dasharray="2,6"/>')
    legend_y = T + 10
    styles = [("agents", "agents_ms", ""), ("world and loop", "world_ms", ' stroke-dasharray="8,4"'),
              ("planner", "planner_ms_tick", ' stroke-dasharray="2,3"')]
    for i, (alg, rows) in enumerate(results.items()):
        c = colors[i % len(colors)]
        for label, key, dash in styles:
            line = [(X(r["uavs"]), Y(r[key])) for r in rows if r[key] > 0]
            if len(line) < 2:
                continue
            d = " ".join(f"{x:.1f},{y:.1f}" for x, y in line)
            s.append(f'<polyline points="{d}" fill="none" stroke="{c}" stroke-width="2"{dash}/>')
            s += [f'<circle cx="{x:.1f}" cy="{y:.1f}" r="3" fill="{c}"/>' for x, y in line]
            s.append(f'<line x1="{W - R + 10}" x2="{W - R + 40}" y1="{legend_y}" y2="{legend_y}" stroke="{c}" '
                     f'stroke-width="2"{dash}/>')
            s.append(f'<text x="{W - R + 46}" y="{legend_y + 4}">{alg}: {label}</text>')
            legend_y += 18
    s.append(f'<line x1="{W - R + 10}" x2="{W - R + 40}" y1="{legend_y}" y2="{legend_y}" stroke="#999" '
             f'stroke-dasharray="2,6"/>')
    s.append(f'<text x="{W - R + 46}" y="{legend_y + 4}">slope 1 (linear in N)</text>')
    s.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(s) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tiles", default="2,3,4,5,6,7")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--planner-duration", type=float, default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--algorithms", "--algorithm", dest="algorithms", default="coordfield")
    ap.add_argument("--out", default=None, help="keep the scenarios and runs here")
    ap.add_argument("--markdown", default=None, help="write the page here (and its SVG plot beside it)")
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="cf-scale-")
    os.makedirs(out, exist_ok=True)
    tiles = [int(t) for t in a.tiles.split(",")]
    start = time.time()
    results = {}
    for alg in a.algorithms.split(","):
        dur = a.planner_duration if (alg in PLANNERS and a.planner_duration) else a.duration
        results[alg] = []
        for k in tiles:
            r = run_one(k, alg, dur, a.seed, out)
            results[alg].append(r)
            print(f"  {alg} {k}x{k}: {r['uavs']} UAVs, tick p50 {r['tick_ms']:.1f} ms", file=sys.stderr)
    wall = time.time() - start
    cmd = (f"COORDFIELD={BIN} python3 scripts/scale_sweep.py --tiles {a.tiles} --duration {a.duration:g}"
           + (f" --planner-duration {a.planner_duration:g}" if a.planner_duration else "")
           + f" --seed {a.seed} --algorithms {a.algorithms}" + (f" --markdown {a.markdown}" if a.markdown else ""))
    body = "\n".join(table(alg, rows) for alg, rows in results.items())
    print(f"`{cmd}`\n\n{body}")
    if a.markdown:
        svg_path = os.path.splitext(a.markdown)[0].lower() + ".svg"
        svg(results, svg_path)
        cpu = platform.processor() or platform.machine()
        durs = ", ".join(f"{alg} {rows[0]['duration']:g} s" for alg, rows in results.items())
        page = [f"# Scaling: wall time per tick up to {max(r['uavs'] for rows in results.values() for r in rows)} UAVs\n",
                f"Generated by `{cmd}`.\n",
                f"Machine: {cpu}, {os.cpu_count()} cores; {wall:.0f} s wall in all. Each size is metro's construction "
                f"over k × k tiles of the default city at its density (20 UAVs and their tasks, traffic and pads per "
                f"tile; 7 × 7 is `scenarios/metro.toml`), run inproc with the scenario's own parameters (`[field] "
                f"horizon_m` 1000), seed {a.seed}, one episode per cell of {durs}. *tick p50*: the median wall time of "
                f"a tick, and *tick mean* its mean; *agents*: the mean decision time times N (inproc runs the agents "
                f"one after another on one thread); *planner*: the mean re-plan time times re-plans per tick; "
                f"*world and loop*: the rest of the mean tick (the world's step, the radio, the broadcast, the loop). A benchmark of this machine at the time it ran, not a test.\n",
                f"![wall time per tick against N, log-log]({os.path.basename(svg_path)})\n", body]
        stem = os.path.splitext(a.markdown)[0]
        commentary = os.path.join(os.path.dirname(stem), os.path.basename(stem).lower() + "-commentary.md")
        if os.path.exists(commentary):
            page.append("## Commentary\n\n" + open(commentary).read().strip() + "\n")
        with open(a.markdown, "w") as f:
            f.write("\n".join(page))
    return 0


if __name__ == "__main__":
    sys.exit(main())

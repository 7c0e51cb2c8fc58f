#!/usr/bin/env python3
"""Compare the metrics of two CoordField JSON documents (bench --json, bench.json, run --json
or summary.json) and print IDENTICAL or every difference.

    python3 scripts/cmpmetrics.py BEFORE.json AFTER.json

Timing keys (wall time, compute per tick or re-plan, decision time, latency) are machine
noise, not behaviour, and are skipped; every other number must be bit-identical (compared as
the JSON text of the value, so 0.1 and 0.1000000001 differ). Exit 0 when identical, 1 when
not, 2 on a file that cannot be read.

A refactor that claims to preserve behaviour saves the bench JSON of fixed seeds before,
runs this after (DEVELOPERS' guide); this is the one script for it.
"""
import json
import sys

# Keys whose values are wall-clock measurements, or name the run and its folder (`command` is
# the command line as typed, with its own `--out`).
TIMING = {
    "wall_time_s", "plan_ms_mean", "decision_us_mean", "decision_us_p50", "decision_us_p99",
    "tick_wall_us_p50", "tick_wall_us_p99", "tick_wall_us_mean", "out_dir", "timing_metrics", "jobs", "run_id",
    "compute_ms", "latency", "round_trip_us", "plan_ms", "elapsed_s", "command",
}


def walk(path, a, b, out):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in TIMING:
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'after' if k not in a else 'before'}")
                continue
            walk(f"{path}/{k}", a[k], b[k], out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: {len(a)} entries before, {len(b)} after")
        for i, (x, y) in enumerate(zip(a, b)):
            walk(f"{path}[{i}]", x, y, out)
    elif json.dumps(a) != json.dumps(b):
        out.append(f"{path}: {json.dumps(a)} -> {json.dumps(b)}")


def main():
    if len(sys.argv) != 3:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    try:
        docs = [json.load(open(p)) for p in sys.argv[1:]]
    except (OSError, ValueError) as e:
        print(f"cmpmetrics: {e}", file=sys.stderr)
        return 2
    diffs = []
    walk("", docs[0], docs[1], diffs)
    if not diffs:
        print("IDENTICAL")
        return 0
    for d in diffs[:200]:
        print(d)
    if len(diffs) > 200:
        print(f"... and {len(diffs) - 200} more")
    print(f"DIFFERENT: {len(diffs)} values")
    return 1


if __name__ == "__main__":
    sys.exit(main())

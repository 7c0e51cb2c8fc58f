#!/bin/sh
# The largest fleet that holds real time with the agents split over two hosts (issue 17):
# `coordfield latency --across-namespaces --realtime` at each N, on one host and across three
# network namespaces (root only). A run "holds" when it had 0 missed deadlines, 0 incomplete
# ticks and no UAV lost (the `holds_realtime` key); N holds when every one of its REPEAT runs
# held. Run from the repository root:
#
#   sh scripts/latency-sweep.sh [UAVS [HZ [TICKS]]]    # defaults: 20,50,100,150,200 10 300
#
# Environment: REPEAT (runs per N, default 1), PAUSE (seconds between runs, default 60, so
# that the load a big fleet's own processes leave decays), COORDFIELD (the binary).
# Writes out/latency-sweep-<time>/n<N>-<r>/ (each run's folder), n<N>-<r>.json (its
# document) and sweep.json (every run, the load average before it, and the largest N that
# held on one host and across), and prints the table. The machine may be shared: the load is
# in every row.
set -eu
B=${COORDFIELD:-target/release/coordfield}
UAVS=${1:-20,50,100,150,200}
HZ=${2:-10}
TICKS=${3:-300}
REPEAT=${REPEAT:-1}
PAUSE=${PAUSE:-60}
OUT=out/latency-sweep-$(date -u +%Y%m%d-%H%M%S)
mkdir -p "$OUT"
first=1
for r in $(seq 1 "$REPEAT"); do
  for n in $(echo "$UAVS" | tr ',' ' '); do
    [ -n "$first" ] || sleep "$PAUSE"
    first=
    run=n$n-$r
    load=$(cut -d' ' -f1-3 /proc/loadavg)
    echo "== N=$n, run $r, load $load" >&2
    echo "$load" >"$OUT/$run.load"
    if ! $B latency --across-namespaces --realtime --hz "$HZ" --ticks "$TICKS" --uavs "$n" --raw-samples 1000 \
      --json --out "$OUT/$run" >"$OUT/$run.json" 2>"$OUT/$run.err"; then
      echo "== N=$n, run $r failed: $(tail -n 1 "$OUT/$run.err")" >&2
    fi
  done
done
python3 - "$OUT" "$UAVS" "$HZ" "$TICKS" "$REPEAT" <<'EOF'
import json, sys
out, hz, ticks, repeat = sys.argv[1], float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
uavs = [int(n) for n in sys.argv[2].split(",")]
rows = []
for n in uavs:
    for r in range(1, repeat + 1):
        run = f"{out}/n{n}-{r}"
        row = {"uavs": n, "run": r, "load": open(f"{run}.load").read().strip()}
        try:
            d = json.load(open(f"{run}.json"))
        except (OSError, ValueError):
            row["failed"] = (open(f"{run}.err").read().strip().splitlines() or ["no output"])[-1]
            rows.append(row)
            continue
        a = d["across_namespaces"]
        for side, x in (("same_host", d), ("across", a)):
            row[side] = {k: x[k] for k in ("missed_deadlines", "incomplete_ticks", "uavs_lost", "holds_realtime")}
            row[side]["round_trip_us"] = [x["tick_round_trip_us"]["p50"], x["tick_round_trip_us"]["p99"]]
        row["raw_zenoh_us"] = [a["raw_zenoh_us"]["p50"], a["raw_zenoh_us"]["p99"]]
        rows.append(row)
def largest(side):
    held = [n for n in uavs if all(r.get(side, {}).get("holds_realtime") for r in rows if r["uavs"] == n)]
    return max(held) if held else None
doc = {"hz": hz, "ticks": ticks, "repeat": repeat, "rows": rows,
       "largest_holding_same_host": largest("same_host"), "largest_holding_across": largest("across")}
json.dump(doc, open(f"{out}/sweep.json", "w"), indent=1)
print(f"real time at {hz:g} Hz, {ticks} ticks; missed deadlines/incomplete ticks/UAVs lost, tick round trip p50/p99 µs; in {out}")
print(f"{'N':>4} {'run':>3}  {'load (1, 5, 15 min)':<20} {'one host':<34} {'across two namespaces':<34} raw zenoh p50/p99")
cell = lambda s: (f"{s['missed_deadlines']}/{s['incomplete_ticks']}/{s['uavs_lost']} "
                  f"{'holds' if s['holds_realtime'] else 'FAILS'} ({s['round_trip_us'][0]:.0f}/{s['round_trip_us'][1]:.0f})")
for r in sorted(rows, key=lambda r: (r["uavs"], r["run"])):
    head = f"{r['uavs']:>4} {r['run']:>3}  {r['load']:<20}"
    if "failed" in r:
        print(f"{head} failed: {r['failed']}")
    else:
        print(f"{head} {cell(r['same_host']):<34} {cell(r['across']):<34} {r['raw_zenoh_us'][0]:.0f}/{r['raw_zenoh_us'][1]:.0f}")
print(f"largest N that held in every run: one host {doc['largest_holding_same_host']}, "
      f"across two namespaces {doc['largest_holding_across']}")
EOF

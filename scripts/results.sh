#!/bin/sh
# Regenerate the tuned parameter files and every page of docs/results/ (issue 14), one
# command per artefact, each timed. Run from the repository root on an otherwise idle
# machine: `sh scripts/results.sh` (about an hour on 2 cores). Steps can be run alone:
# `sh scripts/results.sh tune|results|ablation|scaling|radio`.
#
# Tuning uses seeds 1-8 of the default scenario only (K = 16 trials each, two stages);
# every page reports seeds 101-150 (fewer rounds where the page says so), disjoint from them,
# and scenarios nobody tuned on. Development comparisons use seeds 1001 and up (DESIGN.md §6).
# Each page prints the command that made it, as typed, every flag included.
set -eu
B=target/release/coordfield
K=${K:-16}
cargo build --release -p coordinator
step() { what=$1; shift; echo "== $what: $*" >&2; start=$(date +%s); "$@"; echo "== $what took $(( $(date +%s) - start )) s" >&2; }
only=${1:-}

if [ -z "$only" ] || [ "$only" = tune ]; then
  step "tune (K=$K)" $B tune --algorithm all --trials "$K" --seeds 1-8 --out tuned
fi
if [ -z "$only" ] || [ "$only" = results ]; then
  step "results default" $B bench --rounds 50 --seed-base 101 --algorithms all --params tuned \
    --out out/results-default --markdown docs/results/RESULTS.md
  for sc in small-fleet lossy-radio dense-city surge; do
    step "results $sc" $B bench --rounds 50 --seed-base 101 --algorithms all --params tuned \
      --scenario "scenarios/$sc.toml" --out "out/results-$sc" --markdown "docs/results/RESULTS-$sc.md"
  done
  # 64 UAVs in an 1800 m city (issue 23): each episode costs about twenty default ones, so
  # 10 rounds of CoordField, the tuned Hungarian and CBBA only.
  step "results large-fleet" $B bench --rounds 10 --seed-base 101 --algorithms coordfield,hungarian,cbba --params tuned \
    --scenario scenarios/large-fleet.toml --out out/results-large-fleet --markdown docs/results/RESULTS-large-fleet.md
fi
if [ -z "$only" ] || [ "$only" = ablation ]; then
  step ablation $B bench --rounds 20 --seed-base 101 --ablation --algorithms coordfield --params tuned \
    --out out/ablation --markdown docs/results/ABLATION.md
  # The switches of issue 23 at 20 ticks of link latency, where the claims' timing and dead
  # reckoning matter.
  step "ablation late links" $B bench --rounds 20 --seed-base 101 --params tuned \
    --algorithms coordfield,coordfield-no-claim-timing,coordfield-no-dead-reckoning,coordfield-no-finish-areas,coordfield-no-tail,coordfield-no-scarcity \
    --scenario docs/results/late-links.toml --out out/ablation-late --markdown docs/results/ABLATION-late.md
fi
if [ -z "$only" ] || [ "$only" = scaling ]; then
  # Issue 24: 10 rounds per cell up to 100 UAVs, for the decentralized pair and the tuned
  # Hungarian (the metaheuristics' re-plans make a 100-UAV cell of theirs too long to run).
  step scaling $B bench --sweep --sweep-uavs 10,20,50,100 --sweep-arrivals 1,3 --rounds 10 --seed-base 101 \
    --algorithms coordfield,hungarian,cbba --params tuned --out out/scaling --markdown docs/results/SCALING.md
  # The timing sweep up to 1,000 UAVs (metro's tiles), with its log-log plot; the planner's
  # episodes are half a second: its figure is the time per re-plan.
  step "scaling timing" env COORDFIELD=$B python3 scripts/scale_sweep.py --tiles 2,3,4,5,6,7 --duration 30 \
    --planner-duration 0.5 --seed 1 --algorithms coordfield,cbba,hungarian --markdown docs/results/SCALING-timing.md
fi
if [ -z "$only" ] || [ "$only" = radio ]; then
  step radio $B bench --radio --rounds 10 --seed-base 101 --params tuned --out out/radio \
    --markdown docs/results/RADIO.md
fi

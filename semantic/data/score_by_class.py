#!/usr/bin/env python3
"""Score a coordfield binary's parser on the labelled instructions, per class (issue 16).

Usage: python3 semantic/data/score_by_class.py [--binary PATH] [--dataset FILE]
           [--split SPLIT] [--json] [--show-errors]

Runs `BINARY parse --json -- TEXT` once per instruction of the split (default `adversarial`)
and scores it by the TPA rules of semantic/data/README.md: an expected rejection is right
when `parse` exits 2; otherwise the parse is right when it exits 0 with the same number of
tasks as the label and the tasks pair one-to-one (any pairing) with the right type, target,
weight and an anchor within 25 m. Per-field accuracy: the share of instructions for which
some one-to-one pairing gets that field right for every pair (a right rejection counts as
right on every field; a wrong rejection, a missed one or a wrong task count as wrong on
every field). Results are grouped by the `class` key (lines without one count as `-`).
Any other exit status of `parse` is counted wrong and listed on stderr.
"""
import argparse
import json
import math
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
FIELDS = ("type", "target", "location", "weight")
TOLERANCE_M = 25.0


def field_ok(field, got, want):
    if field == "location":
        return math.hypot(got["x"] - want["x"], got["y"] - want["y"]) <= TOLERANCE_M
    return got[field] == want[field]


def perfect_matching(got, want, ok):
    """True when every expected task pairs with its own produced task under ok(g, w)."""
    owner = [None] * len(got)

    def place(w, seen):
        for g in range(len(got)):
            if g not in seen and ok(got[g], want[w]):
                seen.add(g)
                if owner[g] is None or place(owner[g], seen):
                    owner[g] = w
                    return True
        return False

    return len(got) == len(want) and all(place(w, set()) for w in range(len(want)))


def parse(binary, text):
    """(tasks or None when rejected, problem or None)."""
    p = subprocess.run([binary, "parse", "--json", "--", text], capture_output=True, text=True)
    if p.returncode == 2:
        return None, None
    if p.returncode != 0:
        return None, f"exit {p.returncode}: {p.stderr.strip()}"
    try:
        return json.loads(p.stdout)["tasks"], None
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        return None, f"unreadable output ({e}): {p.stdout.strip()!r}"


def score(row, tasks, problem):
    """(tpa right, {field: right})."""
    expect = row["expect"]
    if problem is None and "reject" in expect and tasks is None:
        return True, dict.fromkeys(FIELDS, True)
    if problem is not None or "reject" in expect or tasks is None or len(tasks) != len(expect["tasks"]):
        return False, dict.fromkeys(FIELDS, False)
    want = expect["tasks"]
    fields = {f: perfect_matching(tasks, want, lambda g, w, f=f: field_ok(f, g, w)) for f in FIELDS}
    right = perfect_matching(tasks, want, lambda g, w: all(field_ok(f, g, w) for f in FIELDS))
    return right, fields


def summary(rows):
    n = len(rows)
    out = {"instructions": n, "right": sum(r for r, _ in rows)}
    out["tpa"] = out["right"] / n if n else None
    for f in FIELDS:
        out[f"{f}_accuracy"] = sum(fs[f] for _, fs in rows) / n if n else None
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--binary", default="coordfield", help="coordfield binary (default: coordfield on PATH)")
    ap.add_argument("--dataset", default=str(HERE / "instructions.jsonl"))
    ap.add_argument("--split", default="adversarial", help="split to score (default adversarial; 'all' for every line)")
    ap.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    ap.add_argument("--show-errors", action="store_true", help="list every wrong instruction on stderr")
    args = ap.parse_args()

    try:
        lines = Path(args.dataset).read_text(encoding="utf-8").splitlines()
        rows = [json.loads(line) for line in lines if line.strip()]
    except (OSError, json.JSONDecodeError) as e:
        print(f"score_by_class: cannot read dataset {args.dataset}: {e}", file=sys.stderr)
        return 2
    rows = [r for r in rows if args.split == "all" or r.get("split") == args.split]
    if not rows:
        print(f"score_by_class: no instruction of split {args.split!r} in {args.dataset}", file=sys.stderr)
        return 2

    by_class = defaultdict(list)
    everything = []
    problems = 0
    for row in rows:
        try:
            tasks, problem = parse(args.binary, row["text"])
        except OSError as e:
            print(f"score_by_class: cannot run {args.binary}: {e}", file=sys.stderr)
            return 2
        right, fields = score(row, tasks, problem)
        by_class[row.get("class", "-")].append((right, fields))
        everything.append((right, fields))
        if problem is not None:
            problems += 1
            print(f"problem {row['id']}: {problem}", file=sys.stderr)
        if not right and args.show_errors:
            got = "rejected" if tasks is None else json.dumps(tasks)
            print(f"wrong {row['id']} [{row.get('class', '-')}]: {row['text']!r}\n  got  {got}\n  want {json.dumps(row['expect'])}",
                  file=sys.stderr)

    result = {"binary": args.binary, "dataset": args.dataset, "split": args.split, "overall": summary(everything),
              "classes": {c: summary(v) for c, v in by_class.items()}, "parse_failures": problems}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"{'class':18s} {'n':>4s} {'right':>5s} {'TPA':>6s} {'type':>6s} {'target':>6s} {'loc':>6s} {'weight':>6s}")
        for name, s in list(result["classes"].items()) + [("overall", result["overall"])]:
            print(f"{name:18s} {s['instructions']:4d} {s['right']:5d} {s['tpa']:6.3f} "
                  + " ".join(f"{s[f + '_accuracy']:6.3f}" for f in FIELDS))
    return 0


if __name__ == "__main__":
    sys.exit(main())

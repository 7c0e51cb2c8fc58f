#!/usr/bin/env python3
"""Validate coordinator/data/instructions.jsonl and print its counts.

Usage: python3 coordinator/data/validate.py [instructions.jsonl] [gazetteer-seed1.txt]

Checks: every line is one JSON object with exactly the keys id, split, text, expect; ids are
unique and spelled <split>-NNNN; expect is either {"tasks": [...]} (1..16 tasks) or
{"reject": true, "why": ...}; every task has exactly type, target, x, y, radius, weight with
allowed values (patrol => area; tracking => pedestrian|crowd|vehicle); coordinates in
[0, 1000]; weight in {0.25, 0.5, 0.75, 1.0}; each anchor is consistent with its radius
(a DESIGN.md section 4 region, a gazetteer place of the seed-1 city, or explicit coordinates
with radius 30 lying in free space, so the validation gate never moves them); positive
instructions have 3 to 40 words. Exit status 1 on any error.
"""
import json
import re
import sys
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATASET = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "instructions.jsonl"
GAZETTEER = Path(sys.argv[2]) if len(sys.argv) > 2 else HERE / "gazetteer-seed1.txt"

TYPES = {"patrol", "tracking", "inspection"}
TARGETS = {"area", "point", "pedestrian", "crowd", "vehicle", "traffic_light"}
MOVING = {"pedestrian", "crowd", "vehicle"}
WEIGHTS = {0.25, 0.5, 0.75, 1.0}
WHY = {"no task", "gibberish", "out of map", "injection"}
TASK_KEYS = {"type", "target", "x", "y", "radius", "weight"}
REGIONS = {  # DESIGN.md section 4: (x, y, radius)
    (250, 750, 250), (750, 750, 250), (250, 250, 250), (750, 250, 250),  # quadrants
    (500, 750, 250), (500, 250, 250), (750, 500, 250), (250, 500, 250),  # sides
    (500, 500, 150),  # city centre / downtown
    (500, 500, 500),  # whole city / no place named
}
# Park blocks of City::generate(&CityParams::default(), 1) (x0, x1, y0, y1): free space.
PARKS_SEED1 = [
    (760, 840, 60, 140), (160, 240, 260, 340), (460, 540, 360, 440), (460, 540, 460, 540),
    (860, 940, 460, 540), (260, 340, 560, 640), (860, 940, 560, 640), (160, 240, 660, 740),
    (460, 540, 660, 740), (560, 640, 660, 740), (760, 840, 860, 940), (860, 940, 860, 940),
]


def in_building(x, y):
    """Default city: roads at 50 + 100 i (20 m wide), one building per non-park block,
    inset 1 m from the road edges, open strips beyond the outermost roads."""
    def block(c):
        off = (c - 50) % 100
        i = int((c - 50) // 100)
        return i if 0 <= i < 9 and 11 <= off <= 89 else None
    bi, bj = block(x), block(y)
    if bi is None or bj is None:
        return False
    return not any(x0 <= x <= x1 and y0 <= y <= y1 for x0, x1, y0, y1 in PARKS_SEED1)


def load_places():
    places = []
    for line in GAZETTEER.read_text(encoding="utf-8").splitlines():
        if line.startswith(("#", "intersection\t", "road\t")) or not line.strip():
            continue
        name, kind, x, y, r = line.split("\t")
        places.append((name, kind, float(x), float(y), float(r)))
    return places


def words(text):
    return len(re.findall(r"[A-Za-z0-9]+(?:['.][A-Za-z0-9]+)*", text))


def main():
    places = load_places()
    errors = []
    ids = set()
    c = {s: Counter() for s in ("dev", "test")}

    def err(lineno, msg):
        errors.append(f"line {lineno}: {msg}")

    for lineno, line in enumerate(DATASET.read_text(encoding="utf-8").splitlines(), 1):
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            err(lineno, f"not JSON: {e}")
            continue
        if not isinstance(row, dict) or set(row) != {"id", "split", "text", "expect"}:
            err(lineno, "must be an object with exactly id, split, text, expect")
            continue
        rid, split, text, expect = row["id"], row["split"], row["text"], row["expect"]
        if split not in c:
            err(lineno, f"split {split!r}")
            continue
        if not isinstance(rid, str) or not re.fullmatch(rf"{split}-\d{{4}}", rid):
            err(lineno, f"id {rid!r} does not match split {split}")
        if rid in ids:
            err(lineno, f"duplicate id {rid}")
        ids.add(rid)
        if not isinstance(text, str):
            err(lineno, "text must be a string")
            continue
        n = c[split]
        n["instructions"] += 1
        if not isinstance(expect, dict):
            err(lineno, "expect must be an object")
            continue
        if "reject" in expect:
            if set(expect) != {"reject", "why"} or expect["reject"] is not True or expect["why"] not in WHY:
                err(lineno, f"bad rejection {expect}")
                continue
            n["rejections"] += 1
            n[f"reject: {expect['why']}"] += 1
            continue
        tasks = expect.get("tasks")
        if set(expect) != {"tasks"} or not isinstance(tasks, list) or not 1 <= len(tasks) <= 16:
            err(lineno, "expect must be {'tasks': [1..16 tasks]} or a rejection")
            continue
        if not 3 <= words(text) <= 40:
            err(lineno, f"{words(text)} words (want 3..40): {text!r}")
        n[f"{len(tasks)}-task instructions"] += 1
        for t in tasks:
            if not isinstance(t, dict) or set(t) != TASK_KEYS:
                err(lineno, f"task keys {t}")
                continue
            ty, tg, x, y, r, w = (t[k] for k in ("type", "target", "x", "y", "radius", "weight"))
            if ty not in TYPES or tg not in TARGETS:
                err(lineno, f"type/target {ty}/{tg}")
                continue
            if ty == "patrol" and tg != "area":
                err(lineno, "patrol task must have target area")
            if ty == "tracking" and tg not in MOVING:
                err(lineno, f"tracking task must follow a moving target, not {tg}")
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (x, y, r, w)):
                err(lineno, "x, y, radius, weight must be numbers")
                continue
            if not (0 <= x <= 1000 and 0 <= y <= 1000):
                err(lineno, f"({x}, {y}) outside the map")
            if w not in WEIGHTS:
                err(lineno, f"weight {w}")
            # anchor / radius consistency
            if r == 30:
                kind = "coordinates"
                if in_building(x, y):
                    err(lineno, f"explicit point ({x}, {y}) lies inside a building")
            elif (round(x), round(y), r) in REGIONS and float(x).is_integer() and float(y).is_integer():
                kind = "whole city" if r == 500 and (x, y) == (500, 500) else "region"
            else:
                match = [p for p in places if abs(p[2] - x) < 0.01 and abs(p[3] - y) < 0.01 and p[4] == r]
                if not match:
                    err(lineno, f"anchor ({x}, {y}) r={r} is no region, gazetteer place or explicit point")
                    continue
                kind = {"Landmark": "landmark", "Park": "landmark", "Intersection": "intersection",
                        "Road": "road"}[match[0][1]]
            if ty == "inspection" and tg == "point" and kind not in ("coordinates", "landmark", "intersection"):
                err(lineno, f"inspection of a point needs coordinates, a landmark or an intersection, not a {kind}")
            if ty == "inspection" and tg == "area" and kind not in ("region", "whole city", "road"):
                err(lineno, f"inspection of an area needs a region or road, not a {kind}")
            n["tasks"] += 1
            n[f"type {ty}"] += 1
            n[f"target {tg}"] += 1
            n[f"weight {w}"] += 1
            n[f"location {kind}"] += 1

    keys = sorted(set(c["dev"]) | set(c["test"]), key=lambda k: (k not in ("instructions", "rejections", "tasks"), k))
    total = c["dev"]["instructions"] + c["test"]["instructions"]
    print(f"{'':32s} {'dev':>5s} {'test':>5s} {'all':>5s}")
    for k in keys:
        print(f"{k:32s} {c['dev'][k]:5d} {c['test'][k]:5d} {c['dev'][k] + c['test'][k]:5d}")
    if total:
        print(f"split: dev {c['dev']['instructions'] / total:.1%}, test {c['test']['instructions'] / total:.1%}")
    for k in keys:
        if c["dev"][k] == 0 or c["test"][k] == 0:
            errors.append(f"'{k}' occurs in only one split")
    if total < 300 or c["dev"]["rejections"] + c["test"]["rejections"] < 30:
        errors.append("need at least 300 instructions and 30 rejections")
    for e in errors:
        print("ERROR", e, file=sys.stderr)
    print("OK" if not errors else f"{len(errors)} error(s)")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())

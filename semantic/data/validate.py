#!/usr/bin/env python3
"""Validate semantic/data/instructions.jsonl and print its counts.

Usage: python3 semantic/data/validate.py [instructions.jsonl] [gazetteer-seed1.txt]

Checks: every line is one JSON object with exactly the keys id, split, text, expect (and, in
the adversarial split only, class between split and text); ids are unique, spelled
<split>-NNNN and numbered by line; expect is either {"tasks": [...]} (1..3 tasks in dev and
test, 1..16 in adversarial) or {"reject": true, "why": ...}; every task has exactly type,
target, x, y, radius, weight with allowed values (patrol => area; tracking =>
pedestrian|crowd|vehicle); coordinates in [0, 1000]; weight in {0.25, 0.5, 0.75, 1.0}; each
anchor is consistent with its radius (a DESIGN.md section 4 region, a gazetteer place of the
seed-1 city, or explicit coordinates with radius 30 lying in free space, so the validation
gate never moves them); positive instructions have 3 to 40 words.
Adversarial split (issue 16): class is one of CLASSES; explicit coordinates of the
user-coordinates class may lie inside a building (each positive item of that class has at
least one point more than 25 m inside one, so a parser that moves the point fails the 25 m
test); the relative-place class may also anchor on a landmark or intersection moved 100 m
(or a distance written in the text) along one of 8 compass directions, or on the midpoint
of two such places, and such an anchor is never more than 25 m inside a building.
Exit status 1 on any error.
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
SPLITS = ("dev", "test", "adversarial")
CLASSES = ("unknown-place", "generic-verb", "priority-phrase", "count", "relative-place", "user-coordinates")
ADV_WHY = WHY | {"unknown place"}
MAX_TASKS = {"dev": 3, "test": 3, "adversarial": 16}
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


def building_depth(x, y):
    """How far (m) the point lies inside its building: 0 in free space, else the distance to
    the nearest edge of the building (free space begins about 1 m beyond it)."""
    if not in_building(x, y):
        return 0.0
    lo = [50 + 100 * int((c - 50) // 100) + 11 for c in (x, y)]
    return min(min(c - l, l + 78 - c) for c, l in zip((x, y), lo))


def relative_anchor(x, y, r, text, places):
    """True when (x, y, r) is a landmark (r 60) or intersection (r 20) moved along a compass
    direction by 100 m or by a distance written in the text, or the midpoint of two places
    (r 20 when both are intersections, else 60)."""
    anchors = [p for p in places if p[1] in ("Landmark", "Park", "Intersection")]
    dists = {100.0} | {float(d) for d in re.findall(r"(\d+(?:\.\d+)?)\s*(?:m|metres|meters)\b", text)}
    dirs = [(0, 1), (0, -1), (1, 0), (-1, 0)] + [(sx / 2**0.5, sy / 2**0.5) for sx in (1, -1) for sy in (1, -1)]
    close = lambda ax, ay: abs(ax - x) < 0.01 and abs(ay - y) < 0.01
    for _, _, px, py, pr in anchors:
        if pr == r and any(close(px + dx * d, py + dy * d) for dx, dy in dirs for d in dists):
            return True
    for i, a in enumerate(anchors):
        for b in anchors[i + 1:]:
            want = 20 if a[4] == 20 and b[4] == 20 else 60
            if want == r and close((a[2] + b[2]) / 2, (a[3] + b[3]) / 2):
                return True
    return False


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
    c = {s: Counter() for s in SPLITS}
    by_class = {k: Counter() for k in CLASSES}

    def err(lineno, msg):
        errors.append(f"line {lineno}: {msg}")

    for lineno, line in enumerate(DATASET.read_text(encoding="utf-8").splitlines(), 1):
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            err(lineno, f"not JSON: {e}")
            continue
        if not isinstance(row, dict) or row.get("split") not in c:
            err(lineno, f"must be an object with a split in {SPLITS}")
            continue
        rid, split, text, expect = row.get("id"), row["split"], row.get("text"), row.get("expect")
        want_keys = ["id", "split", "text", "expect"] if split != "adversarial" else ["id", "split", "class", "text", "expect"]
        if list(row) != want_keys:
            err(lineno, f"{split} line must have exactly the keys {', '.join(want_keys)}, in that order")
            continue
        cls = row.get("class")
        if split == "adversarial" and cls not in CLASSES:
            err(lineno, f"class {cls!r} (want one of {', '.join(CLASSES)})")
            continue
        if not isinstance(rid, str) or not re.fullmatch(rf"{split}-\d{{4}}", rid):
            err(lineno, f"id {rid!r} does not match split {split}")
        elif int(rid[-4:]) != lineno:
            err(lineno, f"id {rid} is not numbered by its line ({lineno})")
        if rid in ids:
            err(lineno, f"duplicate id {rid}")
        ids.add(rid)
        if not isinstance(text, str):
            err(lineno, "text must be a string")
            continue
        n = c[split]
        n["instructions"] += 1
        k = by_class[cls] if cls else Counter()
        k["instructions"] += 1
        if not isinstance(expect, dict):
            err(lineno, "expect must be an object")
            continue
        if "reject" in expect:
            whys = ADV_WHY if split == "adversarial" else WHY
            if set(expect) != {"reject", "why"} or expect["reject"] is not True or expect.get("why") not in whys:
                err(lineno, f"bad rejection {expect}")
                continue
            n["rejections"] += 1
            n[f"reject: {expect['why']}"] += 1
            k["rejections"] += 1
            continue
        tasks = expect.get("tasks")
        most = MAX_TASKS[split]
        if set(expect) != {"tasks"} or not isinstance(tasks, list) or not 1 <= len(tasks) <= most:
            err(lineno, f"expect must be {{'tasks': [1..{most} tasks]}} or a rejection")
            continue
        if not 3 <= words(text) <= 40:
            err(lineno, f"{words(text)} words (want 3..40): {text!r}")
        n[f"{len(tasks)}-task instructions"] += 1
        k["tasks"] += len(tasks)
        deepest = 0.0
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
            match = [p for p in places if abs(p[2] - x) < 0.01 and abs(p[3] - y) < 0.01 and p[4] == r]
            if r == 30:
                kind = "coordinates"
                depth = building_depth(x, y)
                if depth > 0 and cls == "user-coordinates":
                    kind = "coordinates in a building"
                    deepest = max(deepest, depth)
                elif depth > 0:
                    err(lineno, f"explicit point ({x}, {y}) lies inside a building")
            elif (round(x), round(y), r) in REGIONS and float(x).is_integer() and float(y).is_integer():
                kind = "whole city" if r == 500 and (x, y) == (500, 500) else "region"
            elif match:
                kind = {"Landmark": "landmark", "Park": "landmark", "Intersection": "intersection",
                        "Road": "road"}[match[0][1]]
            elif cls == "relative-place" and relative_anchor(x, y, r, text, places):
                kind = "relative"
                if building_depth(x, y) > 25:
                    err(lineno, f"relative anchor ({x}, {y}) lies more than 25 m inside a building")
            else:
                also = " nor a relative place the text describes" if cls == "relative-place" else ""
                err(lineno, f"anchor ({x}, {y}) r={r} is no region, gazetteer place or explicit point{also}")
                continue
            if ty == "inspection" and tg == "point" and kind not in (
                "coordinates", "coordinates in a building", "landmark", "intersection", "relative"
            ):
                err(lineno, f"inspection of a point needs coordinates, a landmark or an intersection, not a {kind}")
            if ty == "inspection" and tg == "area" and kind not in ("region", "whole city", "road"):
                err(lineno, f"inspection of an area needs a region or road, not a {kind}")
            n["tasks"] += 1
            n[f"type {ty}"] += 1
            n[f"target {tg}"] += 1
            n[f"weight {w}"] += 1
            n[f"location {kind}"] += 1
        if cls == "user-coordinates" and deepest <= 25:
            err(lineno, "a user-coordinates item needs a point more than 25 m inside a building")

    order = lambda k: (k not in ("instructions", "rejections", "tasks"), re.sub(r"^\d+", lambda m: m[0].zfill(3), k))
    keys = sorted(set().union(*c.values()), key=order)
    total = c["dev"]["instructions"] + c["test"]["instructions"]
    print(f"{'':36s} {'dev':>5s} {'test':>5s} {'dev+test':>8s} {'adversarial':>12s}")
    for k in keys:
        print(f"{k:36s} {c['dev'][k]:5d} {c['test'][k]:5d} {c['dev'][k] + c['test'][k]:8d} {c['adversarial'][k]:12d}")
    if total:
        print(f"split: dev {c['dev']['instructions'] / total:.1%}, test {c['test']['instructions'] / total:.1%}")
    print(f"\n{'adversarial class':36s} {'instructions':>12s} {'rejections':>10s} {'tasks':>5s}")
    for cls in CLASSES:
        k = by_class[cls]
        print(f"{cls:36s} {k['instructions']:12d} {k['rejections']:10d} {k['tasks']:5d}")
    for k in sorted(set(c["dev"]) | set(c["test"]), key=order):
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

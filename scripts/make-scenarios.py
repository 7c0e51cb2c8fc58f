#!/usr/bin/env python3
"""Write the scaled scenarios from the default one: `scenarios/large-fleet.toml` (issue 23:
64 UAVs in an 1800 m city) and `scenarios/metro.toml` (issue 24: 1,000 UAVs in a 7070 m
city), each at the default's density of UAVs, tasks and traffic per km².

    python3 scripts/make-scenarios.py            # from the repository root, after a build

The default's instructions are parsed once by the built binary (`coordfield parse --json`),
so both files pin their tasks in map coordinates (the region names of DESIGN.md §4 are for
the 1000 m map). Both were written before any tuning of issues 22-24, and are never tuned on.
"""
import json
import os
import subprocess
import sys
import tomllib

BIN = os.environ.get("COORDFIELD", "target/release/coordfield")


def default_instructions():
    sc = tomllib.load(open("scenarios/default.toml", "rb"))
    out = []
    for ins in sc["instruction"]:
        r = subprocess.run([BIN, "parse", "--json", "--", ins["text"]], capture_output=True, text=True, check=True)
        out.append({**ins, "tasks": json.loads(r.stdout)["tasks"]})
    return out


def task_toml(t):
    return ('{ type = "%s", target = "%s", x = %.1f, y = %.1f, radius = %.1f, weight = %s }'
            % (t["type"], t["target"], t["x"], t["y"], t["radius"], t["weight"]))


def body_of(header, name, replace):
    text = open("scenarios/default.toml").read()
    text = text[: text.index("# ---- timed instructions")]
    first = text.index('name = "default"')
    text = header + text[first:].replace('name = "default"', f'name = "{name}"', 1)
    for a, b in replace.items():
        assert a in text, a
        text = text.replace(a, b)
    return text


def instruction(at, text, tasks, repeat=None):
    s = f"\n[[instruction]]\nat_s = {at:.1f}\ntext = \"{text}\"\n"
    if repeat:
        s += f"repeat_every_s = {repeat}\ndeadline_s = 290.0\n"
    return s + "tasks = [" + ", ".join(task_toml(t) for t in tasks) + "]\n"


def large_fleet(src):
    S, C = 1.8, 900.0
    header = """# Scenario `large-fleet` (issue 23): 64 UAVs (32 + 32) in an 1800 m city, at the default's
# density of UAVs, tasks and traffic per km² (3.24 km², 3.24 times the default's area): nine
# standing district patrols instead of four quadrants, the default's point-task instructions
# three times over (scaled to the map and turned by 0°, 90° and 180° about its centre, 5 s
# apart), emergent events, vehicles and pedestrians at 3.24 times the default's rates, 13
# charging pads. Its orders pin their tasks in map coordinates, since the region names of
# DESIGN.md §4 are for the 1000 m map. Made by scripts/make-scenarios.py.
# Written before any tuning of issue 22 or 23; never tuned on. Everything not said here is
# the default scenario's.
"""
    pads = [[300.0 + 600 * i, 300.0 + 600 * j] for j in range(3) for i in range(3)]
    pads += [[600.0, 600.0], [1200.0, 600.0], [600.0, 1200.0], [1200.0, 1200.0]]
    body = body_of(header, "large-fleet", {
        "station = [500.0, 500.0]": "station = [900.0, 900.0]",
        "station_range_m = 1000.0": "station_range_m = 1300.0",
        "size_m = 1000.0": "size_m = 1800.0",
        "vehicles = 120": "vehicles = 390",
        "pedestrians = 400": "pedestrians = 1300",
        "count = 10\n": "count = 32\n",
        "crowd_per_min = 0.3": "crowd_per_min = 0.97",
        "incident_per_min = 0.3": "incident_per_min = 0.97",
        "signal_fault_per_min = 0.2": "signal_fault_per_min = 0.65",
        "suspect_per_min = 0.4": "suspect_per_min = 1.3",
        "# Charging pads (empty list: four pads at the free points nearest the quadrant centres).\n[charging]\npads = []":
            "# Charging pads: the nine district centres and four points between them (one pad per ~5\n"
            "# UAVs, as in the default).\n[charging]\npads = " + json.dumps(pads),
    })
    out = [body, "# ---- timed instructions (pinned tasks, map metres) --------------------------------------\n"]
    names = ["south-west", "south", "south-east", "west", "central", "east", "north-west", "north", "north-east"]
    for k, (x, y) in enumerate(pads[:9]):
        area = {"type": "patrol", "target": "area", "x": x, "y": y, "radius": 300.0, "weight": 0.5}
        out.append(instruction(0.0, f"Patrol the {names[k]} district", [area], repeat=300.0))

    def turn(x, y, k):
        dx, dy = x - C, y - C
        for _ in range(k):
            dx, dy = -dy, dx
        return C + dx, C + dy

    for copy in range(3):
        for ins in src:
            if ins.get("repeat_every_s"):
                continue
            tasks = []
            for t in ins["tasks"]:
                x, y = turn(t["x"] * S, t["y"] * S, copy)
                tasks.append({**t, "x": x, "y": y, "radius": t["radius"] * S if t["radius"] >= 100 else t["radius"]})
            turned = ["", " (turned 90°)", " (turned 180°)"][copy]
            out.append(instruction(ins["at_s"] + 5.0 * copy, ins["text"].replace('"', "'") + turned, tasks))
    return "".join(out)


def metro(src, N=7, name="metro"):
    T = 1010.0  # N × N tiles of 1010 m: 49 tiles make a 7070 m city, 50 km²
    header = """# Scenario `metro` (issue 24): 1,000 UAVs (500 + 500) in a 7070 m city, at the default's
# density of UAVs, tasks and traffic per km² (50 km²: 49 tiles of 1010 m, each with the
# default's four quadrant patrols and its point-task instructions, scaled by 1.01 and moved
# to the tile; emergent events, vehicles and pedestrians at 50 times the default's rates; four
# charging pads per tile). It needs fleets, live tasks and task specs beyond the fixed caps
# of before issue 24 (MAX_UAVS 256, MAX_TASKS 128, MAX_SPECS 512), and a UAV looks 1 km
# (`horizon_m`, issue 24). Made by scripts/make-scenarios.py. Written before any tuning of
# issues 22-24; never tuned on.
"""
    pads = [[T * (i + q[0]), T * (j + q[1])] for j in range(N) for i in range(N) for q in
            ((0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75))]
    half = T * N / 2
    if N != 7:
        header = (f"# Scenario `{name}`: metro's construction over {N} x {N} tiles ({20 * N * N} UAVs), for the\n"
                  "# scaling sweep (scripts/scale-sweep.sh); not shipped, never tuned on.\n")
    k = N * N / 49
    body = body_of(header, name, {
        "station = [500.0, 500.0]": f"station = [{half:.1f}, {half:.1f}]",
        "station_range_m = 1000.0": "station_range_m = 5000.0",
        "size_m = 1000.0": f"size_m = {T * N:.1f}",
        "vehicles = 120": f"vehicles = {round(6000 * k)}",
        "pedestrians = 400": f"pedestrians = {round(20000 * k)}",
        "count = 10\n": f"count = {500 if N == 7 else 10 * N * N}\n",
        "crowd_per_min = 0.3": f"crowd_per_min = {15.0 * k:.1f}",
        "incident_per_min = 0.3": f"incident_per_min = {15.0 * k:.1f}",
        "signal_fault_per_min = 0.2": f"signal_fault_per_min = {10.0 * k:.1f}",
        "suspect_per_min = 0.4": f"suspect_per_min = {20.0 * k:.1f}",
        "max_live = 128": "max_live = 1024",
        "geodesic = true\n": "geodesic = true\n# Issue 24: a UAV looks 1 km (tasks and pads farther are not in its field; its distances\n"
            "# are searched to 1.5 km), so that its decision costs what the work near it costs, not\n# the city.\nhorizon_m = 1000.0\n",
        "# Charging pads (empty list: four pads at the free points nearest the quadrant centres).\n[charging]\npads = []":
            "# Charging pads: four per tile, at the tiles' quadrant centres.\n[charging]\npads = " + json.dumps(pads),
    })
    out = [body, "# ---- timed instructions (pinned tasks, map metres) --------------------------------------\n"]
    for j in range(N):
        for i in range(N):
            for ins in src:
                tasks = [{**t, "x": T * i + t["x"] * T / 1000, "y": T * j + t["y"] * T / 1000,
                          "radius": t["radius"] * T / 1000 if t["radius"] >= 100 else t["radius"]} for t in ins["tasks"]]
                text = ins["text"].replace('"', "'") + f" (tile {i},{j})"
                out.append(instruction(ins["at_s"], text, tasks, repeat=ins.get("repeat_every_s")))
    return "".join(out)


def main():
    src = default_instructions()
    if len(sys.argv) == 4 and sys.argv[1] == "--tiles":
        # python3 scripts/make-scenarios.py --tiles N FILE: metro's construction over N × N tiles
        n = int(sys.argv[2])
        open(sys.argv[3], "w").write(metro(src, n, f"metro-{n}x{n}"))
        return 0
    open("scenarios/large-fleet.toml", "w").write(large_fleet(src))
    open("scenarios/metro.toml", "w").write(metro(src))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Break the information rule on purpose, one way at a time, and check that a test catches
each break (issue 22). Run it on a spare worktree, never on the one you work in: it edits a
file, runs the tests that guard the rule, puts the file back, and goes on.

    git worktree add /tmp/cf-mutations HEAD && python3 scripts/mutations.py /tmp/cf-mutations [M1,M10,...]

Prints one line per mutation: CAUGHT (a named test failed), NOT CAUGHT, or MUTATION NOT
APPLICABLE (the code it edits has changed: update the mutation). Exit 1 unless every one is
caught.
"""
import subprocess, sys, json
ROOT = sys.argv[1] if len(sys.argv) > 1 else "."
MUTATIONS = [
 ("M1 a slice leaks other UAVs' sightings (any in-service UAV's view)", "world/src/sim.rs",
  "            let d = (task.pos - u.pos).norm();\n            (d <= u.sensing).then(|| {",
  "            let d = state.uavs.iter().filter(|o| o.in_service()).map(|o| (task.pos - o.pos).norm()).fold(f64::INFINITY, f64::min);\n            (d <= u.sensing).then(|| {",
  ["-p", "coordinator", "--test", "integration", "--", "scrambling_everything"]),
 ("M2 a slice tells the agent the fleet's lowest charge", "world/src/sim.rs",
  "    slice.me = pose_of(u, env);",
  "    slice.me = pose_of(u, env);\n    slice.me.charge = state.uavs.iter().map(Uav::charge).fold(1.0, f64::min);",
  ["-p", "coordinator", "--test", "integration", "--", "scrambling_everything"]),
 ("M3 the broadcast carries the tracking target's true position every tick", "world/src/task.rs",
  "        w.pos = [self.report_pos.x, self.report_pos.y];",
  "        w.pos = [self.pos.x, self.pos.y];",
  ["-p", "world", "--test", "integration", "--", "information::"]),
 ("M4 the broadcast carries the world's service-dependent sigma", "world/src/task.rs",
  "        w.sigma = (sigma0 * sigma0 + 2.0 * diffusion * age).sqrt();",
  "        w.sigma = self.sigma;",
  ["-p", "world", "--test", "integration", "--", "information::two_worlds"]),
 ("M5 completion leaks: the world drops a task from the broadcast when it finds it complete", "world/src/sim.rs",
  "            task.status = Status::Completed;\n            task.end_t = t_after;",
  "            task.status = Status::Completed;\n            task.end_t = t_after;\n            task.removed_t = Some(t_after);",
  ["-p", "world", "--test", "integration", "--", "information::a_task_completed_out_of"]),
 ("M6 the uplink ignores the station's range", "world/src/radio.rs",
  "    radio.station_reaches([pos.x, pos.y])\n        && (loss <= 0.0",
  "    (radio.station_reaches([pos.x, pos.y]) || true)\n        && (loss <= 0.0",
  ["-p", "world", "--test", "integration", "--", "information::the_ground_station_hears"]),
 ("M7 the planner hears every UAV's state, not the station's arrivals (inproc)", "coordinator/src/episode/mod.rs",
  "        self.telemetry.hear(self.msg.live_tasks(), &arrived);",
  "        let all: Vec<AgentState> = self.history.back().map(|(_, s)| s.clone()).unwrap_or_default();\n        let _ = &arrived;\n        self.telemetry.hear(self.msg.live_tasks(), &all);",
  ["-p", "coordinator", "--lib", "--", "the_planner_never_knows"]),
 ("M8 an agent opens the station service", "uav-agent/src/shell.rs",
  "        let cmd_pub = channels::publisher(&rc.agent_command(&node)?, &names.agent_command)?;",
  "        let _station = rc.station(&node)?;\n        let cmd_pub = channels::publisher(&rc.agent_command(&node)?, &names.agent_command)?;",
  ["-p", "coordinator", "--test", "integration", "--", "information::no_code_under"]),
 ("M9 an agent does not drop a task it believes complete (the old urgency w(1-0.5p) keeps pulling)", "uav-agent/src/decide/mod.rs",
  "        for task in obs.tasks.iter().filter(|t| !self.beliefs.is_done(t.id)) {",
  "        for task in obs.tasks.iter() {",
  ["-p", "uav-agent", "--test", "integration", "--", "an_agent_drops_a_task"]),
 # Issue 23: the claims under delay and the bursty radio.
 ("M10 a claim expires at the fixed age of 10 ticks even under claim_timing (the old cliff)", "uav-agent/src/decide/claims.rs",
  "            age <= explained.saturating_add(STALE_AFTER)",
  "            age <= CLAIM_MAX_AGE + 0 * explained",
  ["-p", "uav-agent", "--lib", "--", "claims::"]),
 ("M11 under claim_timing a nearer approaching claim beats a serving one", "uav-agent/src/decide/claims.rs",
  "        if self.timing {\n            if a.serving != b.serving {",
  "        if self.timing {\n            if a.serving != b.serving && false {",
  ["-p", "uav-agent", "--lib", "--", "claims::"]),
 ("M12 the third parties judge claims by their age, not by the links they crossed (hops ignored)", "uav-agent/src/decide/claims.rs",
  "            let explained = (u64::from(c.hops) + 1).saturating_mul(self.link_ticks);",
  "            let explained = self.link_ticks;",
  ["-p", "uav-agent", "--lib", "--", "claims::"]),
 ("M13 a faded radio loses no more than a good one (bursts ignored between UAVs)", "world/src/radio.rs",
  "                let loss = radio.loss(fade);",
  "                let loss = radio.loss(fade && false);",
  ["-p", "world", "--lib", "--", "radio::"]),
 # Issue 24: the bounded distance search, the horizon, the pads' fallback, the service grid.
 ("M14 a bounded search relaxes cells beyond its bound", "citymap/src/grid.rs",
  "                let nd = d + orth;\n                if nd > max_m {",
  "                let nd = d + orth;\n                if nd > max_m * 10.0 {",
  ["-p", "citymap", "--lib", "--", "grid::"]),
 ("M15 a UAV's field holds tasks far beyond its horizon", "uav-agent/src/decide/mod.rs",
  "- t.radius.max(0.0) <= horizon",
  "- t.radius.max(0.0) <= horizon * 100.0",
  ["-p", "uav-agent", "--test", "integration", "--", "horizon"]),
 ("M16 with no pad within the horizon, no pad counts (the UAV is stranded)", "uav-agent/src/decide/energy.rs",
  "        move |q: Vec2| all || (q - from).norm() <= h",
  "        move |q: Vec2| (all && h <= 0.0) || (q - from).norm() <= h",
  ["-p", "uav-agent", "--test", "integration", "--", "horizon"]),
 ("M17 the service stage asks the grid without the sensing radius", "world/src/sim.rs",
  "grid.near(centre, reach + sensing + 1.0, &mut near);",
  "grid.near(centre, reach, &mut near);",
  ["-p", "world", "--test", "integration", "--", "across_a_grid"]),
 ("M18 an area's pull grows by its open cells, not its open sectors as the planners share it", "uav-agent/src/decide/mod.rs",
  "    let sectors = |cells: u64| sector::split(cells).count() as f64;",
  "    let sectors = |cells: u64| f64::from(cells.count_ones());",
  ["-p", "uav-agent", "--lib", "--", "an_area_pulls_by_its_open_sectors"]),
 ("M20 finishing areas boosts the baselines' UAVs too", "uav-agent/src/decide/mod.rs",
  "if self.params.finish_areas && self.allocation.claim_table().is_some() {",
  "if self.params.finish_areas {",
  ["-p", "uav-agent", "--test", "integration", "--", "finishing_areas_changes"]),
 ("M19 an agent keeps beliefs of every task in the city, whatever its horizon", "uav-agent/src/decide/mod.rs",
  "        let tasks = if self.params.horizon_m > 0.0 { &near[..] } else { obs.tasks };",
  "        let tasks = obs.tasks;",
  ["-p", "uav-agent", "--test", "integration", "--", "beyond_its_horizon"]),
]
only = sys.argv[2].split(",") if len(sys.argv) > 2 else None
if only:
    MUTATIONS = [m for m in MUTATIONS if m[0].split()[0] in only]
results = []
for name, path, old, new, test in MUTATIONS:
    p = f"{ROOT}/{path}"
    src = open(p).read()
    if src.count(old) != 1:
        results.append((name, "MUTATION NOT APPLICABLE")); continue
    open(p, "w").write(src.replace(old, new))
    r = subprocess.run(["cargo", "test", "--release"] + test, cwd=ROOT, capture_output=True, text=True)
    open(p, "w").write(src)
    out = r.stdout + r.stderr
    failed = [l for l in out.splitlines() if " ... FAILED" in l]
    verdict = "CAUGHT" if r.returncode != 0 and failed else ("COMPILE ERROR" if "error[" in out else "NOT CAUGHT")
    results.append((name, verdict, failed[:4]))
    print(name, verdict, failed[:4], flush=True)
sys.exit(0 if all(r[1] == "CAUGHT" for r in results) else 1)

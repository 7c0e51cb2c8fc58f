//! The information rule (DESIGN.md §2) as a property of the source: no agent or gateway code
//! opens the ground station's channel, and no agent code opens the fleet's view or another
//! UAV's slice. The tests that exercise the rule at run time are in `agent_in_world.rs`
//! (scrambled worlds), `world/tests/integration/information.rs` (what the tick, the slices
//! and the station carry) and `coordinator/src/episode` (the planner's telemetry).

use std::path::Path;

use test_support::{files_under, workspace_root};

/// A token a crate's source may not contain, and why.
struct Forbidden {
    token: &'static str,
    why: &'static str,
}

/// Opening the ground station's telemetry (`station`), for the planner only.
const STATION: [Forbidden; 4] = [
    Forbidden { token: ".station(", why: "opens the station service" },
    Forbidden { token: "names.station", why: "names the station service" },
    Forbidden { token: "StationMsg", why: "reads the station's payload" },
    Forbidden { token: "fill_station", why: "fills the station's payload" },
];

/// Opening the fleet's view or writing slices: the supervisor's, the hub's and the world's.
const FLEET_AND_SLICES: [Forbidden; 5] = [
    Forbidden { token: ".fleet(", why: "opens the fleet's statuses" },
    Forbidden { token: "names.fleet", why: "names the fleet's statuses" },
    Forbidden { token: "FleetMsg", why: "reads every UAV's status" },
    Forbidden { token: "create_slices", why: "creates the slices blackboard" },
    Forbidden { token: "SliceWriter", why: "writes other UAVs' slices" },
];

/// Every forbidden token in the code under `dir` (what follows `//` on a line is a comment and
/// is skipped), as `file:line: token (why)`.
fn violations(dir: &Path, forbidden: &[Forbidden]) -> Vec<String> {
    let mut out = Vec::new();
    for path in files_under(dir, "rs") {
        let text = std::fs::read_to_string(&path).expect("read source");
        out.extend(violations_in(&path.display().to_string(), &text, forbidden));
    }
    out
}

fn violations_in(name: &str, text: &str, forbidden: &[Forbidden]) -> Vec<String> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        for f in forbidden.iter().filter(|f| code.contains(f.token)) {
            out.push(format!("{name}:{}: {} ({})", i + 1, f.token, f.why));
        }
    }
    out
}

#[test]
fn no_code_under_uav_agent_or_gateway_opens_the_ground_stations_channel() {
    let root = workspace_root();
    let mut found = violations(&root.join("uav-agent/src"), &STATION);
    found.extend(violations(&root.join("gateway/src"), &STATION));
    assert!(found.is_empty(), "the information rule forbids these:\n{}", found.join("\n"));
}

#[test]
fn no_agent_code_opens_the_fleets_view_or_writes_slices_and_an_agent_reads_its_own_slice_only() {
    let root = workspace_root();
    let found = violations(&root.join("uav-agent/src"), &FLEET_AND_SLICES);
    assert!(found.is_empty(), "the information rule forbids these:\n{}", found.join("\n"));
    // Every slice an agent opens is its own: `SliceReader::new(&slices, args.id)`.
    let mut readers = 0;
    for path in files_under(&root.join("uav-agent/src"), "rs") {
        let text = std::fs::read_to_string(&path).expect("read source");
        for line in text.lines().filter(|l| l.contains("SliceReader::new(")) {
            readers += 1;
            assert!(line.contains("args.id)"), "{}: opens a slice other than its own: {line}", path.display());
        }
    }
    assert_eq!(readers, 1, "the agent process opens exactly one slice reader");
}

#[test]
fn the_scan_finds_a_planted_use_of_the_station_and_ignores_a_comment_about_it() {
    let planted = "fn f(rc: &RunConfig) {\n    let s = rc.station(&node);\n}\n// rc.station(&node) in a comment\n";
    let sut = violations_in("planted.rs", planted, &STATION);
    assert_eq!(sut, ["planted.rs:2: .station( (opens the station service)"]);
}

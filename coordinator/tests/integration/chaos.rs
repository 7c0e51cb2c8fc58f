//! Faults, end to end: the real `coordfield` binary supervising real agent processes that are
//! killed, stopped, restarted or purpose-built to misbehave, and hostile messages published
//! on the real iceoryx2 services of a run. No assertion on wall-clock time.

use std::process::Stdio;
use std::time::{Duration, Instant};

use ipc_types::channels::{self, RunConfig};
use ipc_types::{AgentCommand, PROTOCOL_VERSION, TickMsg};
use serde_json::Value;
use test_support::{SHORT_SCENARIO as SHORT, fresh_dir, iox2_files_of_run, json_of, processes_of_run, run_id_of};

use crate::{coordfield, coordfield_json};

fn n(doc: &Value, key: &str) -> u64 {
    doc[key].as_u64().unwrap_or_else(|| panic!("{key} is not a count in {doc}"))
}

fn ipc(doc: &Value, key: &str) -> u64 {
    doc["ipc"][key].as_u64().unwrap_or_else(|| panic!("ipc.{key} missing in {doc}"))
}

/// Nothing of the run is left: no process, no file with its prefix, and the run says so.
fn assert_nothing_left(doc: &Value) {
    let run_id = doc["run_id"].as_str().expect("run_id");
    assert!(processes_of_run(run_id).is_empty(), "orphans: {:?}", processes_of_run(run_id));
    assert!(iox2_files_of_run(run_id).is_empty(), "leftovers: {:?}", iox2_files_of_run(run_id));
    assert_eq!(doc["orphan_processes"], 0);
    assert_eq!(doc["shm_leftovers"], 0);
}

/// A run of the short scenario (8 UAVs, 120 s) with one purpose-built misbehaving agent.
fn run_with_fault(name: &str, fault: &str) -> Value {
    let doc = coordfield_json(
        &["run", "--scenario", SHORT, "--seed", "3", "--agent-fault", &format!("2={fault}")],
        &fresh_dir(&format!("chaos-{name}")),
    );
    assert_eq!(doc["ticks"], 1200, "the world ran the whole episode: {doc}");
    assert!(n(&doc, "tasks_completed") > 0, "{doc}");
    assert_eq!(doc["supervision"]["world_died"], false);
    assert_nothing_left(&doc);
    doc
}

#[test]
fn killing_5_of_20_agents_mid_run_is_detected_within_2_ticks_and_the_survivors_keep_completing_tasks() {
    let sut = coordfield_json(
        &["chaos", "--scenario", SHORT, "--uavs", "20", "--kill", "5", "--at", "50", "--seed", "4"],
        &fresh_dir("chaos-kill5"),
    );
    assert_eq!(sut["agents_killed"], 5, "{sut}");
    assert_eq!(sut["kills_undetected"], 0, "{sut}");
    let detection = n(&sut, "detection_ticks_max");
    assert!((1..=2).contains(&detection), "detected after {detection} ticks");
    assert_eq!(sut["ticks"], 1200, "the run completed");
    assert!(n(&sut, "tasks_completed_after_faults") > 0, "{sut}");
    assert_eq!(n(&sut, "uavs_lost"), 5);
    assert_eq!(sut["supervision"]["crashes"], 5);
    assert!(sut["baseline_completion_rate"].as_f64().is_some());
    for k in ["tasks_abandoned", "tasks_recovered", "recovery_time_s", "agents_hung", "agents_restarted"] {
        assert!(sut.get(k).is_some_and(|v| !v.is_null()), "missing {k}");
    }
    assert_nothing_left(&sut);
}

#[test]
fn a_restarted_agent_rejoins_its_uav_and_serves_tasks() {
    let sut = coordfield_json(
        &[
            "chaos",
            "--scenario",
            SHORT,
            "--uavs",
            "8",
            "--kill",
            "2",
            "--at",
            "30",
            "--restart",
            "--restart-delay-ms",
            "100",
        ],
        &fresh_dir("chaos-restart"),
    );
    assert_eq!(sut["agents_killed"], 2);
    assert_eq!(n(&sut, "agents_restarted"), 2, "{sut}");
    assert_eq!(n(&sut, "agents_rejoined"), 2, "{sut}");
    let served = sut["rejoined_service_s"].as_f64().expect("rejoined_service_s");
    assert!(served > 0.0, "the restarted agents served no task: {sut}");
    assert_nothing_left(&sut);
}

#[test]
fn a_crashing_agent_is_counted_and_its_uav_given_up_while_the_world_runs_on() {
    let sut = run_with_fault("crash", "crash-after:100");
    assert_eq!(sut["supervision"]["crashes"], 1, "{sut}");
    assert_eq!(sut["agents_detected_dead"], 1, "{sut}");
    assert_eq!(sut["uavs_lost"], 1);
    assert!(sut["supervision"]["cleanups"].as_u64().unwrap_or(0) >= 1, "{sut}");
}

#[test]
fn a_hanging_agent_is_counted_as_hung_and_its_uav_given_up_while_the_world_runs_on() {
    let sut = run_with_fault("hang", "hang-after:100");
    assert_eq!(sut["supervision"]["hangs"], 1, "{sut}");
    assert_eq!(sut["supervision"]["crashes"], 0, "{sut}");
    assert_eq!(sut["uavs_lost"], 1);
}

#[test]
fn an_agent_sending_nan_is_quarantined_counted_and_its_uav_put_on_hold() {
    let sut = run_with_fault("nan", "nan-after:100");
    assert!(ipc(&sut, "nonfinite") > 0, "{sut}");
    assert!(ipc(&sut, "bad_states") > 0, "{sut}");
    assert!(sut["supervision"]["hangs"].as_u64().unwrap_or(0) >= 1, "{sut}");
}

#[test]
fn an_agent_sending_garbage_is_rejected_message_by_message_and_counted() {
    let sut = run_with_fault("garbage", "garbage-after:100");
    for k in ["bad_version", "unknown_id", "impostor_commands", "huge", "duplicate_commands", "impostor_states"] {
        assert!(ipc(&sut, k) > 0, "no {k} counted: {}", sut["ipc"]);
    }
}

#[test]
fn a_restart_policy_brings_a_crashed_agent_back_under_its_limit() {
    let sut = coordfield_json(
        &[
            "run",
            "--scenario",
            SHORT,
            "--agent-fault",
            "5=crash-after:50",
            "--restart-policy",
            "on-failure",
            "--max-restarts",
            "1",
            "--restart-delay-ms",
            "50",
        ],
        &fresh_dir("chaos-policy"),
    );
    assert_eq!(sut["supervision"]["crashes"], 1, "the fault is not passed to the restart: {sut}");
    assert_eq!(sut["supervision"]["restarts"], 1);
    assert_eq!(sut["agents_rejoined"], 1);
    assert_nothing_left(&sut);
}

#[test]
fn when_the_world_dies_the_supervisor_stops_every_agent_and_reports_it() {
    let out = fresh_dir("chaos-worlddies");
    let child = coordfield()
        .args(["run", "--scenario", SHORT, "--realtime", "--duration", "600", "--json", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    assert!(test_support::wait_for_output_begun(&out, "trajectories.csv", 30), "the world never started");
    let run_id = run_id_of(&out, 30).expect("run-id");
    let world = test_support::process_of_run(&run_id, "world").expect("the world process");
    // SAFETY: SIGKILL to the world process of our own run.
    unsafe {
        libc::kill(world as libc::pid_t, libc::SIGKILL);
    }
    let output = child.wait_with_output().expect("wait");
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("world process died"), "{stderr}");
    assert!(output.stdout.is_empty(), "no result document for a failed run");
    assert!(processes_of_run(&run_id).is_empty(), "orphans: {:?}", processes_of_run(&run_id));
    assert!(iox2_files_of_run(&run_id).is_empty(), "leftovers: {:?}", iox2_files_of_run(&run_id));
}

/// A command for `tick` from a process that is no agent of the run.
fn hostile(id: u32, tick: u64, vel: [f64; 2]) -> AgentCommand {
    AgentCommand::new(id, tick, vel)
}

#[test]
fn hostile_messages_on_a_runs_services_are_counted_and_change_nothing() {
    let out = fresh_dir("chaos-hostile");
    let args = ["run", "--scenario", SHORT, "--seed", "6", "--duration", "400", "--json"];
    let child = coordfield().args(args).arg("--out").arg(&out).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn();
    let child = child.expect("spawn");
    let run_id = run_id_of(&out, 30).expect("run-id");
    let rc = RunConfig::new(&run_id, 8).expect("run config");
    let node = rc.node("cf-hostile").expect("node");
    let t_open = Instant::now();
    let tick_sub = channels::subscriber(&rc.tick(&node).expect("tick"), "tick").expect("tick sub");
    let cmd_pub = channels::publisher(&rc.agent_command(&node).expect("cmd"), "cmd").expect("cmd pub");
    // UAV 4's state board has its one writer, UAV 4's agent: nobody else can write there.
    let board = loop {
        match rc.open_state_board(&node, 4, 0) {
            Ok(b) => break b,
            Err(_) if t_open.elapsed() < Duration::from_secs(20) => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => panic!("UAV 4's board never appeared: {e}"),
        }
    };
    let notifier = channels::notifier(&rc.command_event(&node).expect("ev"), "ev").expect("notifier");
    // A payload of another layout cannot even open the run's services.
    let wrong = iceoryx2::prelude::ServiceName::new(&rc.names.agent_command).expect("name");
    let other_layout = node.service_builder(&wrong).publish_subscribe::<[u64; 3]>().open_or_create();
    assert!(other_layout.is_err(), "a payload of another layout was let in");

    let t0 = Instant::now();
    let mut rounds = 0;
    while t0.elapsed() < Duration::from_secs(20) && rounds < 700 {
        let mut tick = None;
        while let Ok(Some(s)) = tick_sub.receive() {
            let m: &TickMsg = &s;
            tick = Some(m.tick);
        }
        // From tick 5 on: by then every agent's own sender owns its id everywhere.
        let Some(k) = tick.filter(|k| *k >= 5) else {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        rounds += 1;
        let mut older = hostile(1, k, [1.0, 0.0]);
        older.version = PROTOCOL_VERSION - 1;
        let kinds = [
            hostile(0, k, [f64::NAN, 0.0]),
            hostile(1, k, [f64::INFINITY, 0.0]),
            hostile(2, k, [1e300, 1e300]),
            hostile(99, k, [1.0, 0.0]),
            hostile(3, k, [9.0, 9.0]),
            older,
            hostile(5, u64::MAX, [0.0; 2]),
        ];
        // One kind per round and at most two messages in flight: the world's queue for this
        // sender holds 4, and the oldest would be overwritten.
        channels::send_copy(&cmd_pub, kinds[rounds % kinds.len()]).expect("send");
        if rounds % 50 == 1 {
            let sut = channels::BoardWriter::new(&board, 4);
            assert!(matches!(sut, Err(channels::ChannelError::BoardTaken { id: 4 })), "{sut:?}");
        }
        let _ = notifier.notify();
        std::thread::sleep(Duration::from_micros(300));
    }
    drop((tick_sub, cmd_pub, board, notifier, node));
    let sut = json_of(&child.wait_with_output().expect("wait"));
    assert!(rounds > 0, "the test never saw a tick");
    for k in ["nonfinite", "huge", "unknown_id", "impostor_commands", "bad_version"] {
        assert!(ipc(&sut, k) > 0, "no {k} counted: {}", sut["ipc"]);
    }
    assert_eq!(sut["uavs_lost"], 0, "hostile traffic cost a UAV: {sut}");
    assert_eq!(sut["missing_commands"], 0, "hostile traffic displaced a real command: {sut}");
    let clean = coordfield_json(
        &["run", "--scenario", SHORT, "--seed", "6", "--duration", "400", "--mode", "inproc"],
        &fresh_dir("chaos-calm"),
    );
    for k in ["tasks_completed", "completion_rate", "coverage_efficiency", "min_separation_m", "building_incursions"] {
        assert_eq!(sut[k], clean[k], "hostile traffic changed {k}");
    }
    assert_nothing_left(&sut);
}

#[test]
fn bad_fault_options_exit_2_with_a_reason_naming_the_option() {
    for (args, needle) in [
        (&["chaos", "--uavs", "20", "--kill", "30"][..], "--kill"),
        (&["chaos", "--at", "9999"][..], "--at"),
        (&["run", "--agent-fault", "3=melt-after:1"][..], "melt"),
        (&["run", "--uavs", "4", "--agent-fault", "9=crash-after:1"][..], "agent 9"),
        (&["latency", "--ticks", "0"][..], "--ticks"),
    ] {
        let sut = coordfield().args(args).arg("--json").output().expect("spawn");
        assert_eq!(sut.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&sut.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&sut.stderr)
        );
        assert!(sut.stdout.is_empty());
    }
}

#[test]
fn killing_the_planner_mid_run_stops_the_plans_while_the_world_and_the_uavs_run_to_the_end() {
    let out = fresh_dir("planner-kill");
    let args = [
        "chaos",
        "--scenario",
        SHORT,
        "--uavs",
        "6",
        "--kill",
        "0",
        "--duration",
        "60",
        "--algorithm",
        "hungarian",
        "--kill-planner-at",
        "30",
    ];
    let doc = coordfield_json(&args, &out);
    assert_eq!(doc["planner_died_tick"], 300, "the world found the planner gone at 30 s");
    assert_eq!(n(&doc, "ticks"), 600, "and stepped on to the end");
    assert_nothing_left(&doc);
    // Without a planner there is nothing to kill.
    let refused = coordfield().args(["chaos", "--kill-planner-at", "30", "--kill", "0"]).output().expect("spawn");
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--kill-planner-at"));
}

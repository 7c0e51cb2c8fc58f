//! The recorded trace: it round-trips through its bytes, and every kind of damaged file is
//! rejected with an error that says what is wrong.

use citymap::geom::v2;
use citymap::scenario::{Scenario, Target, TaskSpec, TaskType};
use world::sim::{self, Env, Pending};
use world::trace::{FORMAT_VERSION, MAGIC, OLDEST_FORMAT_VERSION, Recorder, TaskEvent, Trace, TraceError};

/// An inspection task at `(x, y)` released at `at` s with a deadline of `deadline` s.
fn inspection(at: f64, x: f64, y: f64, deadline: f64) -> Pending {
    Pending {
        release_s: at,
        instruction: 0,
        spec: TaskSpec {
            kind: TaskType::Inspection,
            target: Target::Point,
            x,
            y,
            radius: 30.0,
            weight: 0.8,
            deadline_s: Some(deadline),
            service_s: None,
            service: None,
        },
    }
}

/// A 20 s episode of the built-in scenario with 6 UAVs hovering and two tasks (one expires
/// at 5 s), recorded every tick.
fn recorded() -> Trace {
    let mut sc = Scenario::builtin();
    sc.set_uavs(6);
    sc.duration_s = 20.0;
    let env = Env::new(sc);
    let mut state = sim::init(&env);
    sim::queue_specs(&mut state, [inspection(0.0, 450.0, 550.0, 5.0), inspection(3.0, 250.0, 350.0, 100.0)]);
    let mut sut = Recorder::new(&env);
    let hover = vec![Some(v2(0.0, 0.0)); state.uavs.len()];
    while !sim::finished(&state, &env) {
        sut.record(&state);
        sim::step(&mut state, &env, &hover);
    }
    sut.record(&state);
    sut.record(&state); // the same tick again is ignored
    sut.finish()
}

#[test]
fn a_recorded_trace_holds_every_tick_a_scene_per_second_and_the_task_releases() {
    let sut = recorded();
    assert_eq!(sut.ticks.len(), 201, "ticks 0..=200");
    assert_eq!(sut.scenes.len(), 21, "one scene per simulated second, both ends included");
    assert_eq!(sut.header.uav_kinds.len(), 6);
    assert!(sut.ticks.iter().all(|f| f.uavs.len() == 6));
    assert!(!sut.header.city.buildings.is_empty() && !sut.header.city.lights.is_empty());
    let released: Vec<f64> =
        sut.releases().filter(|(_, e)| matches!(e, TaskEvent::Released { .. })).map(|(t, _)| t).collect();
    assert!(released.len() >= 2 && released[0] < 0.2, "both tasks released: {released:?}");
    let expired = sut.releases().find(|(_, e)| matches!(e, TaskEvent::Expired { id: 0 })).map(|(t, _)| t);
    assert!(expired.is_some_and(|t| (4.9..5.3).contains(&t)), "the first task expires at 5 s: {expired:?}");
    assert!(sut.scenes[2].tasks.iter().any(|t| t.id == 0), "a live task in the scene at 2 s");
    let scene = &sut.scenes[5];
    assert_eq!(scene.vehicles.len(), 120);
    assert_eq!(scene.pedestrians.len(), 400);
    assert_eq!(scene.lights.len(), sut.header.city.lights.len());
    assert!(Scenario::parse(&sut.header.scenario_toml).is_ok(), "the header's scenario regenerates the run");
}

#[test]
fn a_trace_round_trips_through_its_bytes() {
    let sut = recorded();
    let bytes = sut.encode().expect("encode");
    assert_eq!(&bytes[..8], &MAGIC);
    assert_eq!(u16::from_le_bytes([bytes[8], bytes[9]]), FORMAT_VERSION);
    let back = Trace::decode(&bytes).expect("decode");
    assert_eq!(back, sut);
}

#[test]
fn a_truncated_trace_is_rejected_as_truncated_wherever_it_is_cut() {
    let bytes = recorded().encode().expect("encode");
    for cut in [9, 12, 40, bytes.len() / 3, bytes.len() / 2, bytes.len() - 20, bytes.len() - 1] {
        let err = Trace::decode(&bytes[..cut]).expect_err("a cut file must not decode");
        assert!(matches!(err, TraceError::Truncated { .. }), "cut at {cut}: {err}");
        assert!(err.to_string().starts_with("truncated trace"), "{err}");
    }
}

#[test]
fn a_trace_cut_between_records_is_rejected_for_its_missing_end() {
    let sut = recorded();
    let bytes = sut.encode().expect("encode");
    // Walk the records to the boundary before the last one (the end record).
    let mut at = 10;
    let mut boundaries = Vec::new();
    while at < bytes.len() {
        boundaries.push(at);
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
        at += 8 + len;
    }
    let before_end = *boundaries.last().expect("records");
    let err = Trace::decode(&bytes[..before_end]).expect_err("no end record");
    assert!(matches!(err, TraceError::MissingEnd { .. }), "{err}");
    assert!(err.to_string().contains("no end record"), "{err}");
}

#[test]
fn a_corrupted_byte_is_rejected_by_the_record_checksum() {
    let mut bytes = recorded().encode().expect("encode");
    let i = bytes.len() / 2;
    bytes[i] ^= 0x5a;
    let err = Trace::decode(&bytes).expect_err("a flipped byte must not decode");
    let text = err.to_string();
    assert!(
        matches!(err, TraceError::Checksum { .. } | TraceError::Truncated { .. }),
        "a payload byte fails the checksum, a length byte truncates: {text}"
    );
    assert!(text.contains("corrupt trace") || text.contains("truncated trace"), "{text}");
}

#[test]
fn an_unknown_format_version_is_rejected_naming_both_versions() {
    let mut bytes = recorded().encode().expect("encode");
    bytes[8..10].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    let err = Trace::decode(&bytes).expect_err("a future version must not decode");
    assert!(matches!(err, TraceError::UnsupportedVersion { found } if found == FORMAT_VERSION + 1), "{err}");
    let text = err.to_string();
    assert!(text.contains(&format!("version {}", FORMAT_VERSION + 1)), "{text}");
    assert!(text.contains(&format!("reads versions {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION}")), "{text}");
    bytes[8..10].copy_from_slice(&(OLDEST_FORMAT_VERSION - 1).to_le_bytes());
    assert!(matches!(Trace::decode(&bytes), Err(TraceError::UnsupportedVersion { .. })), "a version before the oldest");
}

#[test]
fn a_trace_of_the_previous_format_version_still_reads() {
    let sut = recorded();
    let mut bytes = sut.encode().expect("encode");
    bytes[8..10].copy_from_slice(&OLDEST_FORMAT_VERSION.to_le_bytes());
    assert_eq!(Trace::decode(&bytes).expect("version 1 has no Withdrawn events, else the same"), sut);
}

#[test]
fn a_file_that_is_not_a_trace_is_rejected_for_its_magic_bytes() {
    for bytes in [&b""[..], b"CFTRA", b"{\"not\": \"a trace\"}"] {
        let err = Trace::decode(bytes).expect_err("not a trace");
        assert!(matches!(err, TraceError::NotATrace), "{err}");
        assert!(err.to_string().contains("magic bytes"), "{err}");
    }
}

#[test]
fn bytes_after_the_end_record_are_rejected() {
    let mut bytes = recorded().encode().expect("encode");
    bytes.extend_from_slice(b"junk");
    let err = Trace::decode(&bytes).expect_err("trailing bytes");
    assert!(matches!(err, TraceError::TrailingBytes { extra: 4 }), "{err}");
}

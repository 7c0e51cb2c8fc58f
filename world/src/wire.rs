//! Conversions between the simulation's types and the wire payloads of `ipc-types`, with
//! the validation every message from another process gets.

use ipc_types::check::WireError;
use ipc_types::{AgentCommand, PROTOCOL_VERSION, TaskSpecMsg, task_kind};
use serde::{Deserialize, Serialize};

use crate::sim::Pending;
use citymap::geom::{Vec2, v2};
use citymap::scenario::{Target, TaskSpec, TaskType};

/// `kind` of the marker that closes a batch of specs.
pub const SPEC_END: u8 = 255;

/// Largest speed (m/s) a command may carry on the wire; beyond it the command is garbage
/// (the simulation separately quarantines anything above 10 × the UAV's own limit).
pub const MAX_WIRE_SPEED: f64 = 1.0e4;

/// What the world rejected at the wire, by reason (`world-result.json`, `ipc` object).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct IpcCounters {
    /// Messages of another protocol version.
    pub bad_version: u64,
    /// Messages naming a UAV id the run does not have.
    pub unknown_id: u64,
    /// Commands with NaN or infinite numbers.
    pub nonfinite: u64,
    /// Commands with absurdly large speeds.
    pub huge: u64,
    /// Commands or hellos for a UAV from a sender other than its agent.
    pub impostor_commands: u64,
    /// A second command for the same UAV and tick (the first one counts).
    pub duplicate_commands: u64,
    /// States with a bad version, id or non-finite numbers.
    pub bad_states: u64,
    /// States on one UAV's board claiming another UAV's id.
    pub impostor_states: u64,
    /// Receive errors reported by iceoryx2.
    pub receive_errors: u64,
}

impl IpcCounters {
    /// Count the rejection `e` of a command.
    pub fn count_command(&mut self, e: &WireError) {
        match e {
            WireError::Version { .. } => self.bad_version += 1,
            WireError::UnknownUav { .. } => self.unknown_id += 1,
            WireError::NonFinite { .. } => self.nonfinite += 1,
            WireError::OutOfRange { .. } | WireError::BadCode { .. } => self.huge += 1,
            WireError::Impostor { .. } => self.impostor_commands += 1,
        }
    }

    /// Every rejected message.
    pub fn total(&self) -> u64 {
        self.bad_version
            + self.unknown_id
            + self.nonfinite
            + self.huge
            + self.impostor_commands
            + self.duplicate_commands
            + self.bad_states
            + self.impostor_states
            + self.receive_errors
    }
}

/// Which sender (an iceoryx2 publisher id) speaks for which UAV id.
///
/// The first sender heard for an id owns it. Another sender is an impostor, unless the owner
/// has been released (its UAV was given up) or, for `takeover`, has been silent for more
/// than `silence_ticks` ticks (a restarted agent replacing its dead predecessor).
#[derive(Clone, Debug, Default)]
pub struct SenderBinding {
    owners: Vec<Option<(u128, u64)>>,
}

impl SenderBinding {
    /// A table for `n` UAVs, nobody bound.
    pub fn new(n: usize) -> Self {
        Self { owners: vec![None; n] }
    }

    /// Accept `sender` for `id` at `tick` if it owns the id or the id is free (binding it).
    pub fn check(&mut self, id: u32, sender: u128, tick: u64) -> Result<(), WireError> {
        self.accept(id, sender, tick, None)
    }

    /// As [`Self::check`], but a sender may also take over an owner silent for more than
    /// `silence_ticks` ticks.
    pub fn takeover(&mut self, id: u32, sender: u128, tick: u64, silence_ticks: u64) -> Result<(), WireError> {
        self.accept(id, sender, tick, Some(silence_ticks))
    }

    fn accept(&mut self, id: u32, sender: u128, tick: u64, silence: Option<u64>) -> Result<(), WireError> {
        let n = self.owners.len();
        let Some(slot) = self.owners.get_mut(id as usize) else { return Err(WireError::UnknownUav { id, n }) };
        match *slot {
            Some((owner, last)) if owner != sender => {
                if silence.is_some_and(|s| tick > last.saturating_add(s)) {
                    *slot = Some((sender, tick));
                    Ok(())
                } else {
                    Err(WireError::Impostor { id })
                }
            }
            Some((_, last)) => {
                *slot = Some((sender, last.max(tick)));
                Ok(())
            }
            None => {
                *slot = Some((sender, tick));
                Ok(())
            }
        }
    }

    /// Forget the owner of `id` (its UAV was given up).
    pub fn release(&mut self, id: u32) {
        if let Some(slot) = self.owners.get_mut(id as usize) {
            *slot = None;
        }
    }

    /// True when somebody owns `id`.
    pub fn is_bound(&self, id: u32) -> bool {
        self.owners.get(id as usize).is_some_and(|s| s.is_some())
    }
}

/// The wire form of a queued spec.
pub fn spec_to_msg(p: &Pending, seq: u32, total: u32) -> TaskSpecMsg {
    TaskSpecMsg {
        version: PROTOCOL_VERSION,
        seq,
        total,
        instruction: p.instruction,
        kind: p.spec.kind.code(),
        target: p.spec.target.code(),
        _pad: [0; 6],
        release_s: p.release_s,
        // The world needs only the point it serves the task from.
        pos: p.spec.service_point(),
        radius: p.spec.radius,
        weight: p.spec.weight,
        deadline_s: p.spec.deadline_s.unwrap_or(0.0),
        service_s: p.spec.service_s.unwrap_or(0.0),
    }
}

/// The batch-closing marker for a batch of `total` specs.
pub fn spec_end(total: u32) -> TaskSpecMsg {
    TaskSpecMsg {
        version: PROTOCOL_VERSION,
        seq: total,
        total,
        instruction: 0,
        kind: SPEC_END,
        target: 0,
        _pad: [0; 6],
        release_s: 0.0,
        pos: [0.0; 2],
        radius: 0.0,
        weight: 0.0,
        deadline_s: 0.0,
        service_s: 0.0,
    }
}

/// A validated spec from the wire (`map_size` bounds the coordinates).
pub fn msg_to_spec(m: &TaskSpecMsg, map_size: f64) -> Result<Pending, WireError> {
    if m.version != PROTOCOL_VERSION {
        return Err(WireError::Version { got: m.version });
    }
    let kind = match m.kind {
        task_kind::PATROL => TaskType::Patrol,
        task_kind::TRACKING => TaskType::Tracking,
        task_kind::INSPECTION => TaskType::Inspection,
        code => return Err(WireError::BadCode { field: "kind", code }),
    };
    use ipc_types::target_class as t;
    let target = match m.target {
        t::AREA => Target::Area,
        t::POINT => Target::Point,
        t::PEDESTRIAN => Target::Pedestrian,
        t::CROWD => Target::Crowd,
        t::VEHICLE => Target::Vehicle,
        t::TRAFFIC_LIGHT => Target::TrafficLight,
        code => return Err(WireError::BadCode { field: "target", code }),
    };
    let in_map = |field, v: f64| {
        if v.is_finite() && (0.0..=map_size).contains(&v) {
            Ok(v)
        } else {
            Err(WireError::OutOfRange { field, value: v })
        }
    };
    let positive = |field, v: f64, max: f64| {
        if v.is_finite() && v > 0.0 && v <= max { Ok(v) } else { Err(WireError::OutOfRange { field, value: v }) }
    };
    let optional = |field, v: f64| {
        if v == 0.0 { Ok(None) } else { positive(field, v, 1e7).map(Some) }
    };
    let x = in_map("x", m.pos[0])?;
    let y = in_map("y", m.pos[1])?;
    let radius = positive("radius", m.radius, 2.0 * map_size)?;
    let weight = positive("weight", m.weight, 1.0)?;
    let release_s = if m.release_s.is_finite() && m.release_s >= 0.0 {
        m.release_s
    } else {
        return Err(WireError::OutOfRange { field: "release_s", value: m.release_s });
    };
    Ok(Pending {
        release_s,
        instruction: m.instruction,
        spec: TaskSpec {
            kind,
            target,
            x,
            y,
            radius,
            weight,
            deadline_s: optional("deadline_s", m.deadline_s)?,
            service_s: optional("service_s", m.service_s)?,
            service: None,
        },
    })
}

/// The velocity of a command, after the checks that do not depend on the UAV's limits
/// (the simulation quarantines NaN and absurd speeds itself and counts them).
pub fn command_velocity(c: &AgentCommand, n_uavs: usize) -> Result<Vec2, WireError> {
    if c.version != PROTOCOL_VERSION {
        return Err(WireError::Version { got: c.version });
    }
    if c.id as usize >= n_uavs {
        return Err(WireError::UnknownUav { id: c.id, n: n_uavs });
    }
    if !(c.vel[0].is_finite() && c.vel[1].is_finite()) {
        return Err(WireError::NonFinite { field: "vel" });
    }
    let v = v2(c.vel[0], c.vel[1]);
    if v.norm() > MAX_WIRE_SPEED {
        return Err(WireError::OutOfRange { field: "vel", value: v.norm() });
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pending() -> Pending {
        Pending {
            release_s: 12.5,
            instruction: 3,
            spec: TaskSpec {
                kind: TaskType::Tracking,
                target: Target::Vehicle,
                x: 750.0,
                y: 500.0,
                radius: 250.0,
                weight: 0.75,
                deadline_s: Some(200.0),
                service_s: None,
                service: None,
            },
        }
    }

    #[test]
    fn a_spec_survives_the_wire_unchanged() {
        let sut = pending();
        let back = msg_to_spec(&spec_to_msg(&sut, 0, 1), 1000.0).expect("valid");
        assert_eq!(back, sut);
    }

    #[test]
    fn a_spec_with_a_service_point_reaches_the_world_as_that_point() {
        let mut sut = pending();
        sut.spec.service = Some([760.0, 520.0]);
        let back = msg_to_spec(&spec_to_msg(&sut, 0, 1), 1000.0).expect("valid");
        assert_eq!((back.spec.x, back.spec.y), (760.0, 520.0));
        assert_eq!(back.spec.service_point(), sut.spec.service_point());
    }

    #[test]
    fn an_older_protocol_version_is_rejected() {
        let mut m = spec_to_msg(&pending(), 0, 1);
        m.version = PROTOCOL_VERSION - 1;
        assert!(matches!(msg_to_spec(&m, 1000.0), Err(WireError::Version { .. })));
    }

    #[test]
    fn nan_or_out_of_map_values_are_rejected() {
        let mut m = spec_to_msg(&pending(), 0, 1);
        m.pos[0] = f64::NAN;
        assert!(msg_to_spec(&m, 1000.0).is_err());
        let mut m = spec_to_msg(&pending(), 0, 1);
        m.pos[1] = 5000.0;
        assert!(msg_to_spec(&m, 1000.0).is_err());
        let mut m = spec_to_msg(&pending(), 0, 1);
        m.weight = 3.0;
        assert!(msg_to_spec(&m, 1000.0).is_err());
        let mut m = spec_to_msg(&pending(), 0, 1);
        m.kind = 77;
        assert!(matches!(msg_to_spec(&m, 1000.0), Err(WireError::BadCode { .. })));
    }

    #[test]
    fn a_command_for_a_uav_that_does_not_exist_is_rejected() {
        let c = AgentCommand::new(20, 0, [1.0, 0.0]);
        assert!(matches!(command_velocity(&c, 20), Err(WireError::UnknownUav { .. })));
        assert!(command_velocity(&c, 21).is_ok());
    }

    #[test]
    fn nan_infinite_and_huge_commands_are_rejected_at_the_wire() {
        let ok = AgentCommand::new(1, 0, [1.0, 0.0]);
        for vel in [[f64::NAN, 0.0], [0.0, f64::INFINITY], [1e300, 0.0]] {
            let c = AgentCommand { vel, ..ok };
            assert!(command_velocity(&c, 4).is_err(), "{vel:?}");
        }
        let mut counters = IpcCounters::default();
        for vel in [[f64::NAN, 0.0], [1e300, 0.0]] {
            if let Err(e) = command_velocity(&AgentCommand { vel, ..ok }, 4) {
                counters.count_command(&e);
            }
        }
        assert_eq!((counters.nonfinite, counters.huge), (1, 1));
    }

    #[test]
    fn a_second_sender_for_a_bound_uav_is_an_impostor_until_the_owner_is_released_or_silent() {
        let mut sut = SenderBinding::new(4);
        assert!(sut.check(2, 77, 10).is_ok());
        assert!(sut.check(2, 77, 11).is_ok());
        assert_eq!(sut.check(2, 99, 11), Err(WireError::Impostor { id: 2 }));
        assert_eq!(sut.takeover(2, 99, 13, 5), Err(WireError::Impostor { id: 2 }));
        assert!(sut.takeover(2, 99, 17, 5).is_ok(), "the owner was silent for 6 ticks");
        assert_eq!(sut.check(2, 77, 18), Err(WireError::Impostor { id: 2 }));
        sut.release(2);
        assert!(!sut.is_bound(2));
        assert!(sut.check(2, 77, 19).is_ok());
        assert!(matches!(sut.check(9, 1, 0), Err(WireError::UnknownUav { .. })));
    }
}

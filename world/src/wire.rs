//! Conversions between the simulation's types and the wire payloads of `ipc-types`, with
//! the validation every message from another process gets.

use ipc_types::{AgentCommand, PROTOCOL_VERSION, TaskSpecMsg, task_kind};

use crate::geom::{Vec2, v2};
use crate::scenario::{Target, TaskSpec, TaskType};
use crate::sim::Pending;

/// `kind` of the marker that closes a batch of specs.
pub const SPEC_END: u8 = 255;

/// Why a message from another process was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// Built from another layout version.
    #[error("protocol version {got}, expected {PROTOCOL_VERSION}")]
    Version { got: u32 },
    /// A code outside its enumeration.
    #[error("unknown {field} code {code}")]
    BadCode { field: &'static str, code: u8 },
    /// A number that is NaN, infinite or outside its range.
    #[error("{field} = {value} is out of range")]
    OutOfRange { field: &'static str, value: f64 },
    /// A UAV id this run does not have.
    #[error("UAV id {id} does not exist (the run has {n})")]
    UnknownUav { id: u32, n: usize },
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
        pos: [p.spec.x, p.spec.y],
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
    Ok(v2(c.vel[0], c.vel[1]))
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
}

//! Checks of what arrives from another process that need nothing but the wire layout: every
//! reader of agent states (agents and the world) applies the same rules.

use crate::{AgentState, AssignmentMsg, MAX_UAVS, PROTOCOL_VERSION, sector};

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
    /// A NaN or infinite number where a finite one is needed.
    #[error("{field} is not finite")]
    NonFinite { field: &'static str },
    /// A sender speaking for a UAV that another, still live, sender owns.
    #[error("UAV id {id} belongs to another sender")]
    Impostor { id: u32 },
}

/// A neighbour state's header and numbers checked (version, id, finite position and velocity).
pub fn check_state(s: &AgentState, n_uavs: usize) -> Result<(), WireError> {
    if s.version != PROTOCOL_VERSION {
        return Err(WireError::Version { got: s.version });
    }
    if s.id as usize >= n_uavs {
        return Err(WireError::UnknownUav { id: s.id, n: n_uavs });
    }
    let finite = s.pos.iter().chain(&s.vel).chain(&s.capability).all(|v| v.is_finite())
        && s.gamma.is_finite()
        && s.phi.is_finite()
        && s.charge.is_finite();
    if !finite {
        return Err(WireError::NonFinite { field: "state" });
    }
    Ok(())
}

/// A state read from UAV `board`'s blackboard: [`check_state`], and it must speak for that
/// UAV (only its agent can write there, so another id is a lie by that agent).
pub fn check_board_state(board: u32, s: &AgentState, n_uavs: usize) -> Result<(), WireError> {
    check_state(s, n_uavs)?;
    if s.id != board {
        return Err(WireError::Impostor { id: s.id });
    }
    Ok(())
}

/// A plan from the ground station checked (version, number of entries, sector codes); the
/// planner's hello (`plan_tick = u64::MAX`) passes too.
pub fn check_assignment(a: &AssignmentMsg) -> Result<(), WireError> {
    if a.version != PROTOCOL_VERSION {
        return Err(WireError::Version { got: a.version });
    }
    if a.n_uavs as usize > MAX_UAVS {
        return Err(WireError::OutOfRange { field: "n_uavs", value: f64::from(a.n_uavs) });
    }
    if let Some(bad) = a.sector_of[..a.n_uavs as usize].iter().find(|s| !sector::is_valid(**s)) {
        return Err(WireError::BadCode { field: "sector", code: *bad });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_assignment_with_a_sector_code_outside_the_grid_is_rejected() {
        let mut sut = AssignmentMsg { n_uavs: 3, ..AssignmentMsg::EMPTY };
        sut.sector_of[1] = 15;
        assert_eq!(check_assignment(&sut), Ok(()));
        sut.sector_of[2] = 16;
        assert_eq!(check_assignment(&sut), Err(WireError::BadCode { field: "sector", code: 16 }));
        // Entries beyond n_uavs are not read.
        let beyond = AssignmentMsg { n_uavs: 2, ..sut };
        assert_eq!(check_assignment(&beyond), Ok(()));
        let old = AssignmentMsg { version: PROTOCOL_VERSION - 1, ..AssignmentMsg::EMPTY };
        assert_eq!(check_assignment(&old), Err(WireError::Version { got: PROTOCOL_VERSION - 1 }));
        let many = AssignmentMsg { n_uavs: MAX_UAVS as u32 + 1, ..AssignmentMsg::EMPTY };
        assert!(matches!(check_assignment(&many), Err(WireError::OutOfRange { field: "n_uavs", .. })));
    }
}

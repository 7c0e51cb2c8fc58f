//! Poses of UAVs flown by an external vehicle (`coordfield run --pose-source mavlink`): the
//! agent forwards its vehicle's reported pose in its command, and the world uses it for that
//! UAV instead of its own kinematics, once it passes the checks here.
//!
//! Pure, like the rest of the core: the shell hands in the newest report per UAV and the
//! episode time. A report is used at most once. Between reports the world keeps integrating
//! the UAV's commanded velocity, so the pose it publishes is the vehicle's last report plus
//! at most a tick of prediction; the distance metric counts the integrated motion.

use ipc_types::{command_flags, uav_status};

use crate::sim::{self, WorldState};
use citymap::geom::{Vec2, finite};

/// A reported speed, or a jump between two reports, beyond this many times the UAV's speed
/// limit (plus [`JUMP_SLACK_M`]) is implausible.
pub const PLAUSIBLE_SPEED_FACTOR: f64 = 3.0;
/// Metres of slack on the jump check (telemetry jitter, a first report after a pause).
pub const JUMP_SLACK_M: f64 = 5.0;

/// What one agent reported about its vehicle with its newest command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// [`command_flags`].
    pub flags: u32,
    pub pos: Vec2,
    pub vel: Vec2,
}

/// Why a reported pose was not used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PoseRejected {
    /// NaN or infinite position or velocity.
    #[error("non-finite pose")]
    NonFinite,
    /// The position is off the map.
    #[error("position ({x:.1}, {y:.1}) is off the map")]
    OffMap { x: f64, y: f64 },
    /// The reported speed exceeds the plausible limit.
    #[error("speed {speed:.1} m/s exceeds {limit:.1} m/s")]
    TooFast { speed: f64, limit: f64 },
    /// The position moved further since the previous report than the UAV can fly.
    #[error("jump of {dist:.1} m exceeds {limit:.1} m")]
    Jump { dist: f64, limit: f64 },
    /// The UAV id is not in the run.
    #[error("unknown UAV")]
    UnknownUav,
}

/// The external poses of a run: the last accepted report per UAV and the counts.
#[derive(Debug, Clone, Default)]
pub struct ExternalPoses {
    last: Vec<Option<(f64, Vec2)>>,
    /// Reports used as the UAV's pose.
    pub applied: u64,
    /// Reports that failed a check (counted and ignored).
    pub rejected: u64,
    /// UAVs whose agent reported the vehicle lost (then marked lost).
    pub vehicles_lost: u64,
}

impl ExternalPoses {
    /// Apply the newest report of each UAV (`reports[i]`, taken), at episode time `t`.
    pub fn apply(&mut self, state: &mut WorldState, map_size: f64, reports: &mut [Option<Report>]) {
        let t = state.t;
        if self.last.len() < reports.len() {
            self.last.resize(reports.len(), None);
        }
        for (id, slot) in reports.iter_mut().enumerate() {
            let Some(r) = slot.take() else { continue };
            if r.flags & command_flags::VEHICLE_LOST != 0 {
                if state.uavs.get(id).is_some_and(|u| u.status != uav_status::LOST) {
                    sim::mark_lost(state, id as u32);
                    self.vehicles_lost += 1;
                }
                continue;
            }
            if r.flags & command_flags::EXTERNAL_POSE == 0 {
                continue;
            }
            match check(state, map_size, id, r, self.last[id], t) {
                Ok(()) => {
                    if let Some(u) = state.uavs.get_mut(id)
                        && u.status != uav_status::LOST
                    {
                        u.pos = r.pos;
                        u.vel = r.vel;
                    }
                    self.last[id] = Some((t, r.pos));
                    self.applied += 1;
                }
                Err(_) => self.rejected += 1,
            }
        }
    }
}

/// Is report `r` for UAV `id` plausible, given the previous accepted one `(t, pos)`?
pub fn check(
    state: &WorldState,
    map_size: f64,
    id: usize,
    r: Report,
    prev: Option<(f64, Vec2)>,
    t: f64,
) -> Result<(), PoseRejected> {
    let u = state.uavs.get(id).ok_or(PoseRejected::UnknownUav)?;
    if !finite(r.pos) || !finite(r.vel) {
        return Err(PoseRejected::NonFinite);
    }
    if !(0.0..=map_size).contains(&r.pos.x) || !(0.0..=map_size).contains(&r.pos.y) {
        return Err(PoseRejected::OffMap { x: r.pos.x, y: r.pos.y });
    }
    let limit = PLAUSIBLE_SPEED_FACTOR * u.max_speed;
    let speed = r.vel.norm();
    if speed > limit {
        return Err(PoseRejected::TooFast { speed, limit });
    }
    if let Some((t0, p0)) = prev {
        let dist = (r.pos - p0).norm();
        let max = limit * (t - t0).max(0.0) + JUMP_SLACK_M;
        if dist > max {
            return Err(PoseRejected::Jump { dist, limit: max });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Env;
    use citymap::geom::v2;
    use citymap::scenario::Scenario;

    fn world() -> (Env, WorldState) {
        let mut sc = Scenario::builtin();
        sc.set_uavs(2);
        let env = Env::new(sc);
        let state = sim::init(&env);
        (env, state)
    }

    fn report(pos: Vec2, vel: Vec2) -> Option<Report> {
        Some(Report { flags: command_flags::EXTERNAL_POSE, pos, vel })
    }

    #[test]
    fn a_plausible_external_pose_replaces_the_world_pose() {
        let (env, mut state) = world();
        let size = env.city.params.size_m;
        let mut sut = ExternalPoses::default();
        let p = state.uavs[0].pos + v2(3.0, 0.0);
        let mut reports = vec![report(p, v2(1.0, 0.0)), None];
        sut.apply(&mut state, size, &mut reports);
        assert_eq!((state.uavs[0].pos, state.uavs[0].vel), (p, v2(1.0, 0.0)));
        assert_eq!((sut.applied, sut.rejected), (1, 0));
        assert!(reports[0].is_none(), "a report is used once");
    }

    #[test]
    fn implausible_external_poses_are_counted_and_ignored() {
        let (env, mut state) = world();
        let size = env.city.params.size_m;
        let before = state.uavs[0].pos;
        let mut sut = ExternalPoses::default();
        for r in [
            report(v2(f64::NAN, 1.0), v2(0.0, 0.0)),
            report(v2(-5.0, 10.0), v2(0.0, 0.0)),
            report(v2(10.0, size + 1.0), v2(0.0, 0.0)),
            report(before, v2(500.0, 0.0)),
        ] {
            sut.apply(&mut state, size, &mut [r, None]);
        }
        assert_eq!((sut.applied, sut.rejected), (0, 4));
        assert_eq!(state.uavs[0].pos, before);
        // A teleport between two reports of the same instant.
        sut.apply(&mut state, size, &mut [report(before, v2(0.0, 0.0)), None]);
        sut.apply(&mut state, size, &mut [report(before + v2(200.0, 0.0), v2(0.0, 0.0)), None]);
        assert_eq!((sut.applied, sut.rejected), (1, 5));
    }

    #[test]
    fn a_vehicle_reported_lost_marks_its_uav_lost_once() {
        let (env, mut state) = world();
        let size = env.city.params.size_m;
        let mut sut = ExternalPoses::default();
        let lost = Some(Report { flags: command_flags::VEHICLE_LOST, pos: v2(0.0, 0.0), vel: v2(0.0, 0.0) });
        sut.apply(&mut state, size, &mut [None, lost]);
        sut.apply(&mut state, size, &mut [None, lost]);
        assert_eq!(state.uavs[1].status, uav_status::LOST);
        assert_eq!(sut.vehicles_lost, 1);
    }
}

//! The CoordField world: the seeded city, its traffic, the task lifecycle, UAV kinematics
//! and the metrics, as a pure deterministic simulation core, plus the process shell.
//!
//! **Architecture invariant:** every module but [`shell`] is pure: no I/O, no clock, no
//! global state, randomness only from seeded [`rng::Rng`] streams. `shell` is the only place
//! in this crate that talks to iceoryx2 or the file system.

pub mod city;
pub mod external;
pub mod geom;
pub mod grid;
pub mod hist;
pub mod metrics;
pub mod rng;
pub mod scenario;
pub mod shell;
pub mod sim;
pub mod task;
pub mod trace;
pub mod traffic;
pub mod wire;

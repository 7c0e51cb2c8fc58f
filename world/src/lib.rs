//! The CoordField world: the city's traffic, the task lifecycle, UAV kinematics and the
//! metrics, as a pure deterministic simulation core, plus the process shell. The map, the
//! scenario schema and the other pieces an agent may also know live in `citymap`.
//!
//! **Architecture invariant:** every module but [`shell`] is pure: no I/O, no clock, no
//! global state, randomness only from seeded [`citymap::rng::Rng`] streams. `shell` is the only place
//! in this crate that talks to iceoryx2 or the file system.

pub mod external;
pub mod metrics;
pub mod radio;
pub mod shell;
pub mod sim;
pub mod spatial;
pub mod table;
pub mod task;
pub mod trace;
pub mod traffic;
pub mod wire;

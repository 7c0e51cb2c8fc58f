//! One CoordField UAV agent: its coordination field, its decision and its execution side.
//!
//! **Architecture invariant:** [`decide`], [`field`] and [`execute`] are pure: the agent's
//! decision is a function of its observation and its own memory, so the same code runs in
//! its own process ([`shell`]) and inside `coordfield run --mode inproc`, with the same
//! result.

pub mod beliefs;
pub mod cbba;
pub mod decide;
pub mod execute;
pub mod field;
pub mod lloyd;
pub mod mavlink;
pub mod mavlink_link;
pub mod radio;
pub mod shell;

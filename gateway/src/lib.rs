//! Zenoh between hosts, iceoryx2 within a host: the per-host gateways of a CoordField run.
//!
//! A run spread over several hosts has one **hub** (the world's host, `coordfield run
//! --listen`) and any number of **hosts** (`coordfield agents --connect`), each running the
//! agents of a range of UAV ids. Within every host, every process speaks iceoryx2 exactly as
//! in a one-host run, and no agent, world or planner code knows the network exists. The
//! gateways forward the run's services between the hosts:
//!
//! * [`hub::Hub`] reads each tick from the world, and the states of the tick before from
//!   every state board it can see, and sends them (with any new plan) in one downlink frame.
//!   It mirrors each remote agent with a *proxy* on the world's host: an iceoryx2 node named
//!   like the agent (`cf-agent-<id>`) with its own command publisher, and a mirror of its
//!   state board written from the uplink. The world cannot tell a proxy from an agent: a host
//!   that goes silent, or an agent that dies on it, has its proxy dropped, and the world's
//!   dead-agent rule marks the UAV lost.
//! * [`host::Host`] publishes each downlink's states on mirror boards and then its tick to the
//!   host's agents, and sends each agent's state of tick k and then its command of k in one
//!   uplink frame, with a heartbeat naming the agents that are alive.
//!
//! Zenoh itself is behind [`net`], the one module where the network starts; the frame
//! layout is `ipc_types::net`.

mod boards;
pub mod host;
pub mod hub;
pub mod net;
mod stats;

pub use stats::{Stats, StatsSnapshot};

use std::ops::RangeInclusive;

use ipc_types::channels::ChannelError;
use ipc_types::net::FrameError;

/// The iceoryx2 node names of a gateway's two threads (never `cf-agent-…`).
pub const DOWN_NODE: &str = "cf-gateway-down";
pub const UP_NODE: &str = "cf-gateway-up";

/// What failed in a gateway.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// The network layer failed.
    #[error(transparent)]
    Net(#[from] net::NetError),
    /// The host's own iceoryx2 services could not be opened.
    #[error(transparent)]
    Channel(#[from] ChannelError),
    /// A gateway thread panicked or ended before it was ready.
    #[error("the gateway's {0} thread ended unexpectedly")]
    Thread(&'static str),
    /// The hub refused this host's set-up request (the reason is the hub's).
    #[error("the hub refused this host: {0}")]
    Refused(String),
    /// No hub answered at the endpoint in time.
    #[error("no hub of run {run} answered at {endpoint} within {secs} s (is `coordfield run --listen` running?)")]
    NoHub { run: String, endpoint: String, secs: u64 },
    /// A tick or plan could not be published to this host's agents.
    #[error("cannot publish to the agents: {0}")]
    Publish(#[from] ipc_types::channels::SendError),
    /// A frame from the hub was malformed (only before the run starts; later ones are counted).
    #[error("bad frame: {0}")]
    Frame(#[from] FrameError),
}

/// `A..B`, `A..=B`, `A-B` or `A` as an inclusive range of UAV ids (`4..7` is UAVs 4, 5, 6
/// and 7, as CONTRACT.md writes it).
pub fn parse_range(text: &str) -> Result<RangeInclusive<u32>, String> {
    let bad = || format!("{text:?} is not a UAV range like 4..7, 4-7 or 7");
    let (a, b) = text
        .split_once("..=")
        .or_else(|| text.split_once(".."))
        .or_else(|| text.split_once('-'))
        .unwrap_or((text, text));
    let (a, b) = (a.trim().parse::<u32>().map_err(|_| bad())?, b.trim().parse::<u32>().map_err(|_| bad())?);
    if a > b {
        return Err(format!("UAV range {text:?} is empty (the first id is above the last)"));
    }
    Ok(a..=b)
}

/// The id of the host that runs `uavs` in frames: its first UAV id plus 1 (the hub is 0).
pub fn host_id(uavs: &RangeInclusive<u32>) -> u32 {
    uavs.start().saturating_add(1)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn uav_ranges_parse_and_bad_ones_name_the_text() {
        assert_eq!(parse_range("10-19"), Ok(10..=19));
        assert_eq!(parse_range("7"), Ok(7..=7));
        assert_eq!(parse_range("4..7"), Ok(4..=7), "inclusive, as CONTRACT.md writes it");
        assert_eq!(parse_range("4..=7"), Ok(4..=7));
        for bad in ["", "a-b", "3-", "-4", "1-2-3", "1...3", "..4"] {
            assert!(parse_range(bad).unwrap_err().contains(&format!("{bad:?}")), "{bad}");
        }
        assert!(parse_range("9-3").unwrap_err().contains("empty"));
    }
}

//! The hidden `coordfield latency-peer`: the peer process of `latency`'s raw ping-pong.

use anyhow::Result;

use crate::latency::PeerMode;

/// `coordfield latency-peer`.
#[derive(Debug, clap::Args)]
pub struct PeerArgs {
    #[arg(long)]
    pub run_id: String,
    #[arg(long, value_enum)]
    pub mode: PeerMode,
}

/// Answer the pings of run `--run-id` until told to stop.
pub fn run(args: PeerArgs) -> Result<()> {
    crate::latency::serve_peer(&args.run_id, args.mode)
}

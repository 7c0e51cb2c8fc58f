//! A gateway's counters, shared by its threads.

use std::sync::atomic::{AtomicU64, Ordering};

/// A gateway's counters (relaxed atomics: they are read at the end).
#[derive(Debug, Default)]
pub struct Stats {
    pub frames_out: AtomicU64,
    pub frames_in: AtomicU64,
    pub bytes_out: AtomicU64,
    pub bytes_in: AtomicU64,
    /// Frames or records rejected (malformed, other version, a UAV that is not the sender's).
    pub rejected: AtomicU64,
    /// Commands of a remote UAV that has no proxy (its host was given up).
    pub unproxied_commands: AtomicU64,
    pub proxies_created: AtomicU64,
    pub proxies_dropped: AtomicU64,
    /// Hosts given up for silence, and hosts heard again after that.
    pub hosts_lost: AtomicU64,
    pub hosts_rejoined: AtomicU64,
    /// Ticks forwarded.
    pub ticks: AtomicU64,
}

/// A copy of [`Stats`] at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StatsSnapshot {
    pub frames_out: u64,
    pub frames_in: u64,
    pub bytes_out: u64,
    pub bytes_in: u64,
    pub rejected: u64,
    pub unproxied_commands: u64,
    pub proxies_created: u64,
    pub proxies_dropped: u64,
    pub hosts_lost: u64,
    pub hosts_rejoined: u64,
    pub ticks: u64,
}

impl Stats {
    pub(crate) fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }

    /// The counters now.
    pub fn snapshot(&self) -> StatsSnapshot {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        StatsSnapshot {
            frames_out: g(&self.frames_out),
            frames_in: g(&self.frames_in),
            bytes_out: g(&self.bytes_out),
            bytes_in: g(&self.bytes_in),
            rejected: g(&self.rejected),
            unproxied_commands: g(&self.unproxied_commands),
            proxies_created: g(&self.proxies_created),
            proxies_dropped: g(&self.proxies_dropped),
            hosts_lost: g(&self.hosts_lost),
            hosts_rejoined: g(&self.hosts_rejoined),
            ticks: g(&self.ticks),
        }
    }
}

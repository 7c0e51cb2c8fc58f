//! The episodes of a bench: one per (round, variant), run on worker threads that take them
//! from a shared queue; the outcomes come back by index, whatever the scheduling.

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::{Context, Result, anyhow};
use citymap::scenario::Scenario;

use super::Variant;
use crate::args::Mode;
use crate::commands::parse::BackendName;
use crate::episode::{self, Outcome, ProcessOptions};
use crate::interrupt::{self, Interrupted};
use crate::output::bad;
use crate::progress::Progress;

/// Most rounds of one bench (the queue of every episode is built before the first runs).
pub const MAX_ROUNDS: usize = 100_000;

/// Most worker threads (each has a 32 MiB stack).
pub const MAX_JOBS: usize = 256;

/// How many rounds, from which seed, on how many threads (shared by the bench and the sweep).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rounds {
    pub rounds: usize,
    pub seed_base: u64,
    /// `--jobs`: the worker threads (default: the available cores).
    pub jobs: Option<usize>,
}

/// One episode of the bench.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Job {
    pub variant: usize,
    pub round: usize,
    pub seed: u64,
}

impl Rounds {
    /// The checks of `--rounds`, `--jobs` and `--seed-base`: bad input naming the option.
    pub fn check(&self) -> Result<()> {
        if self.rounds == 0 || self.rounds > MAX_ROUNDS {
            return Err(bad(format!("--rounds must be 1 to {MAX_ROUNDS}, got {}", self.rounds)));
        }
        if self.jobs.is_some_and(|j| j == 0 || j > MAX_JOBS) {
            return Err(bad(format!("--jobs must be 1 to {MAX_JOBS}, got {}", self.jobs.unwrap_or(0))));
        }
        if self.seed_base.checked_add(self.rounds as u64 - 1).is_none() {
            return Err(bad(format!(
                "--seed-base {} + {} rounds overflows the seed range",
                self.seed_base, self.rounds
            )));
        }
        Ok(())
    }

    /// In-process worker threads: `--jobs`, or the available cores.
    pub fn inproc_jobs(&self) -> usize {
        self.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
    }

    /// The seed of the last round.
    pub fn last_seed(&self) -> u64 {
        self.seed_base + self.rounds as u64 - 1
    }

    /// Every (round, variant) episode, round-major, with round r on seed `seed-base + r`.
    pub fn queue(&self, variants: usize) -> Vec<Job> {
        (0..self.rounds)
            .flat_map(|round| (0..variants).map(move |variant| (round, variant)))
            .map(|(round, variant)| Job { variant, round, seed: self.seed_base + round as u64 })
            .collect()
    }
}

/// The episodes of a queue that ran: every outcome, or (after Ctrl-C) those that finished.
#[derive(Debug)]
pub struct Ran {
    /// Per job of the queue, in queue order: its outcome, `None` if it did not finish.
    pub outcomes: Vec<Option<Outcome>>,
    /// A signal stopped the queue ([`crate::interrupt`]) before every job finished.
    pub interrupted: bool,
}

impl Ran {
    /// Every outcome, in queue order ([`Interrupted`] when some are missing).
    pub fn complete(self) -> Result<Vec<Outcome>> {
        if self.interrupted {
            return Err(Interrupted.into());
        }
        self.outcomes
            .into_iter()
            .enumerate()
            .map(|(i, o)| o.ok_or_else(|| anyhow!("episode {i} of the bench produced nothing")))
            .collect()
    }

    /// The jobs that finished and their outcomes, in queue order.
    pub fn finished(self, queue: &[Job]) -> (Vec<Job>, Vec<Outcome>) {
        queue.iter().zip(self.outcomes).filter_map(|(j, o)| o.map(|o| (*j, o))).unzip()
    }
}

/// Run every job of `queue` on `jobs` threads, a step of `progress` each, variant `v` on
/// `bases[v]` (the scenario with that variant's parameters); the outcomes come back in queue
/// order. The first failure (or panic) of an episode stops the others and is returned with the
/// variant, round and seed it happened in. Ctrl-C stops the workers too (the running
/// episodes stop at their next tick), and the episodes that finished come back in a [`Ran`]
/// marked `interrupted`.
pub fn run_queue(
    bases: &[Scenario],
    variants: &[Variant],
    queue: &[Job],
    jobs: usize,
    mode: Mode,
    out: &Path,
    progress: &Progress,
) -> Result<Ran> {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Vec<Mutex<Option<Outcome>>> = queue.iter().map(|_| Mutex::new(None)).collect();
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let worker = || {
        while !failed.load(Ordering::SeqCst) && !interrupt::requested() {
            let i = next.fetch_add(1, Ordering::SeqCst);
            let Some(job) = queue.get(i).copied() else { break };
            let variant = &variants[job.variant];
            match run_caught(&bases[job.variant], variant, job, mode, out) {
                Ok(o) => {
                    *slots[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(o);
                    progress.step(format!("{} round {}", variant.name, job.round));
                }
                Err(e) if e.chain().any(|c| c.is::<Interrupted>()) => break,
                Err(e) => {
                    let e = e.context(format!("{} round {} (seed {})", variant.name, job.round, job.seed));
                    first_error.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(e);
                    failed.store(true, Ordering::SeqCst);
                }
            }
        }
    };
    std::thread::scope(|s| -> Result<()> {
        let handles = (0..jobs)
            .map(|k| {
                std::thread::Builder::new()
                    .name(format!("bench-{k}"))
                    .stack_size(32 << 20)
                    .spawn_scoped(s, worker)
                    .context("cannot start a bench worker thread")
            })
            .collect::<Result<Vec<_>>>()?;
        for h in handles {
            let _ = h.join();
        }
        Ok(())
    })?;
    if let Some(e) = first_error.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    let outcomes: Vec<Option<Outcome>> =
        slots.into_iter().map(|m| m.into_inner().unwrap_or_else(|e| e.into_inner())).collect();
    let interrupted = outcomes.iter().any(Option::is_none) && interrupt::requested();
    Ok(Ran { outcomes, interrupted })
}

/// [`run_one`], with a panic turned into an error.
fn run_caught(base: &Scenario, variant: &Variant, job: Job, mode: Mode, out: &Path) -> Result<Outcome> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_one(base, variant, job, mode, out))).unwrap_or_else(
        |p| {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "panic".to_owned());
            Err(anyhow!("panicked: {msg}"))
        },
    )
}

/// One episode: the base scenario with this round's seed and this variant's algorithm.
fn run_one(base: &Scenario, variant: &Variant, job: Job, mode: Mode, out: &Path) -> Result<Outcome> {
    let mut sc = base.clone();
    sc.seed = job.seed;
    variant.apply(&mut sc);
    // Instructions without pinned tasks go through the semantic parser, as in `run`: the
    // embedded backend (offline, deterministic), over this round's city.
    let specs = crate::instructions::resolve_instructions(&mut sc, &[], BackendName::Embedded)?;
    match mode {
        Mode::Inproc => episode::run_inproc(&sc, specs, None),
        Mode::Process => {
            let dir = out.join("runs").join(format!("{}-r{:03}", variant.name, job.round));
            std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
            episode::run_process(&sc, specs, &dir, &ProcessOptions::default())
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;
    use crate::output::BadInput;

    #[test]
    fn the_queue_is_round_major_with_round_r_on_seed_base_plus_r() {
        let sut = Rounds { rounds: 2, seed_base: 7, jobs: None };
        let q = sut.queue(3);
        assert_eq!(q.len(), 6);
        assert_eq!(q[0], Job { variant: 0, round: 0, seed: 7 });
        assert_eq!(q[2], Job { variant: 2, round: 0, seed: 7 });
        assert_eq!(q[3], Job { variant: 0, round: 1, seed: 8 });
        assert_eq!(sut.last_seed(), 8);
    }

    #[test]
    fn zero_rounds_zero_jobs_and_an_overflowing_seed_are_bad_input_naming_the_option() {
        for (sut, named) in [
            (Rounds { rounds: 0, seed_base: 1, jobs: None }, "--rounds"),
            (Rounds { rounds: 1, seed_base: 1, jobs: Some(0) }, "--jobs"),
            (Rounds { rounds: 3, seed_base: u64::MAX - 1, jobs: None }, "--seed-base"),
        ] {
            let e = sut.check().unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some() && e.to_string().contains(named), "{e}");
        }
        assert!(Rounds { rounds: 2, seed_base: u64::MAX - 1, jobs: Some(1) }.check().is_ok());
    }
}

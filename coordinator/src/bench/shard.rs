//! A bench spread over machines (`bench --shard K/N`, `bench --merge DIR…`; the shell is
//! [`crate::commands::bench`]): which episodes a shard runs, the manifest it writes beside its
//! rows, and the checks that the shards of a merge make exactly one bench.
//!
//! **The share.** Shard K of N runs the contiguous block `⌊(K−1)·E/N⌋ .. ⌊K·E/N⌋` of the
//! bench's E episodes in queue order (round-major: round 0 of every variant, then round 1, …;
//! [`super::queue::Rounds::queue`]). Every episode keeps its round's seed `seed-base + r`, so
//! a shard's rows are exactly the rows the whole run has for those episodes, on any machine.
//! N may not exceed E, so no shard is empty.
//!
//! **The manifest** (`shard.json`) names the shard and everything that makes two shards parts
//! of the same bench ([`Setup`]); a merge takes shards whose setups are equal, one for each K.

use std::ops::Range;

use serde::{Deserialize, Serialize};

use super::{Variant, radio_variants};
use crate::report::METRICS;

/// The manifest's file name in a shard's output folder.
pub const MANIFEST: &str = "shard.json";

/// The `format` of a manifest.
pub const FORMAT: &str = "coordfield-bench-shard/1";

/// `--shard K/N`: the K-th of N shares of the episodes (1 ≤ K ≤ N).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub k: usize,
    pub n: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let Some((k, n)) = text.split_once('/') else {
            return Err(format!("expected K/N (shard K of N, e.g. 1/4), got {text:?}"));
        };
        let number = |s: &str, what: &str| {
            s.trim().parse::<usize>().map_err(|_| format!("{what} of K/N must be a whole number, got {s:?}"))
        };
        let (k, n) = (number(k, "K")?, number(n, "N")?);
        if n == 0 {
            return Err("N of K/N must be at least 1".into());
        }
        if k == 0 || k > n {
            return Err(format!("K of K/N must be 1 to N = {n}, got {k}"));
        }
        Ok(Self { k, n })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

impl Shard {
    /// The queue indices of this shard's episodes out of `episodes`; `None` when N exceeds
    /// the episodes (a shard would be empty).
    pub fn share(self, episodes: usize) -> Option<Range<usize>> {
        (self.n <= episodes).then(|| (self.k - 1) * episodes / self.n..self.k * episodes / self.n)
    }
}

/// Everything that makes two shards parts of the same bench, and all that its documents say
/// about how it was run (`bench.json`, the pages, the chart's title).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setup {
    /// N of `--shard K/N` (1 for a bench run whole).
    pub shards: usize,
    /// The version of the coordfield that ran the episodes.
    pub coordfield: String,
    /// [`ipc_types::PROTOCOL_VERSION`] of that build.
    pub protocol: u32,
    /// The scenario's name, and a fingerprint of the whole resolved scenario
    /// ([`fingerprint`] of its TOML, the `scenario.toml` of the output folder).
    pub scenario: String,
    pub scenario_fingerprint: String,
    pub uavs: usize,
    pub duration_s: f64,
    pub rounds: usize,
    pub seed_base: u64,
    /// `--mode`'s name.
    pub mode: String,
    /// `--radio`: the documents include the radio page.
    pub radio: bool,
    /// The variants in run order (`--algorithms`, `--ablation`, `--radio`).
    pub variants: Vec<VariantSetup>,
    /// With `--params`: per variant, the file it ran with (`null`: the scenario's values).
    pub params: Option<Vec<Option<String>>>,
    /// The metric keys, in the order of the rows.
    pub metrics: Vec<String>,
}

/// One variant of a [`Setup`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantSetup {
    pub name: String,
    /// [`fingerprint`] of the scenario it runs on (the bench's, with its `--params`).
    pub scenario_fingerprint: String,
}

/// `shard.json`: which shard, how long it took, and the bench it belongs to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: String,
    /// K of `--shard K/N`.
    pub shard: usize,
    /// The queue indices of its episodes, `[first, end)`.
    pub episodes: [usize; 2],
    pub jobs: usize,
    pub wall_time_s: f64,
    pub bench: Setup,
}

/// The variants a setup names, as this build defines them (`None` if it lacks one).
pub fn variants_of(setup: &Setup) -> Option<Vec<Variant>> {
    let radio = if setup.radio { radio_variants() } else { Vec::new() };
    setup
        .variants
        .iter()
        .map(|v| radio.iter().find(|r| r.name == v.name).cloned().or_else(|| Variant::from_name(&v.name)))
        .collect()
}

/// The metric keys of this build, as a [`Setup`] lists them.
pub fn metric_keys() -> Vec<String> {
    METRICS.iter().map(|m| m.key.to_owned()).collect()
}

/// A 64-bit FNV-1a of `text`, in hex: the same on every machine.
pub fn fingerprint(text: &str) -> String {
    let hash = text.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    format!("{hash:016x}")
}

/// The first top-level key in which two setups differ, with both values (`None`: equal).
pub fn difference(a: &Setup, b: &Setup) -> Option<String> {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(a), serde_json::to_value(b))
    else {
        return (a != b).then(|| "the setups differ".to_owned());
    };
    a.iter().find(|(k, v)| b.get(*k) != Some(v)).map(|(k, v)| {
        let shown = |v: &serde_json::Value| {
            let t = v.to_string();
            if t.chars().count() > 80 { format!("{}…", t.chars().take(80).collect::<String>()) } else { t }
        };
        format!("{k} {} vs {}", shown(v), b.get(k).map(shown).unwrap_or_default())
    })
}

/// The rows of a shard's `rounds.csv` (as [`super::report::collect`] writes them): per row,
/// the episode's queue index and its metric values, which the text holds exactly (Rust
/// prints an `f64` with the fewest digits that read back to the same bits). Every row must
/// be of `setup`'s variants and rounds, with its round's seed.
pub fn parse_rows(text: &str, setup: &Setup) -> Result<Vec<(usize, Vec<f64>)>, String> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let expected: Vec<&str> =
        ["algorithm", "round", "seed"].into_iter().chain(setup.metrics.iter().map(String::as_str)).collect();
    if header != expected {
        return Err("its header is not algorithm,round,seed and the metrics of the manifest".into());
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.is_empty()) {
        let at = format!("line {}", i + 2);
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != expected.len() {
            return Err(format!("{at} has {} cells, not {}", cells.len(), expected.len()));
        }
        let variant = setup
            .variants
            .iter()
            .position(|v| v.name == cells[0])
            .ok_or_else(|| format!("{at}: {:?} is not a variant of the manifest", cells[0]))?;
        let round = cells[1].parse::<usize>().ok().filter(|r| *r < setup.rounds);
        let round = round.ok_or_else(|| format!("{at}: round {:?} is not one of 0..{}", cells[1], setup.rounds))?;
        let seed = setup.seed_base + round as u64;
        if cells[2].parse::<u64>() != Ok(seed) {
            return Err(format!("{at}: round {round} has seed {:?}, not {seed}", cells[2]));
        }
        let values = cells[3..]
            .iter()
            .map(|c| c.parse::<f64>().map_err(|_| format!("{at}: {c:?} is not a number")))
            .collect::<Result<Vec<f64>, String>>()?;
        rows.push((round * setup.variants.len() + variant, values));
    }
    Ok(rows)
}

/// Why the shards of a merge do not make one bench.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CoverError {
    /// A shard's rows are not exactly the episodes of its share.
    #[error("{dir}: its rounds.csv does not hold exactly the episodes of shard {shard} ({why})")]
    Rows { dir: String, shard: Shard, why: String },
    /// Two folders hold the same shard.
    #[error("shard {shard} is given twice: {first} and {second}")]
    Twice { shard: Shard, first: String, second: String },
    /// A shard is not among the folders.
    #[error("shard {shard} is missing: the merge needs every shard 1/{n} to {n}/{n}", n = shard.n)]
    Missing { shard: Shard },
}

/// One shard of a merge: its folder (for the messages), manifest and parsed rows.
#[derive(Debug, Clone)]
pub struct Part {
    pub dir: String,
    pub manifest: Manifest,
    pub rows: Vec<(usize, Vec<f64>)>,
}

/// The metric values of every episode of the bench, in queue order, from shards of one
/// setup (checked before): each holds exactly its share, and every K from 1 to N is there
/// once.
pub fn assemble(parts: Vec<Part>, episodes: usize) -> Result<Vec<Vec<f64>>, CoverError> {
    let Some(n) = parts.first().map(|p| p.manifest.bench.shards) else {
        return Err(CoverError::Missing { shard: Shard { k: 1, n: 1 } });
    };
    let mut owner: Vec<Option<String>> = vec![None; n];
    let mut values: Vec<Option<Vec<f64>>> = vec![None; episodes];
    for part in parts {
        let shard = Shard { k: part.manifest.shard, n };
        let rows_error = |why: String| CoverError::Rows { dir: part.dir.clone(), shard, why };
        let share = (1..=n).contains(&shard.k).then(|| shard.share(episodes)).flatten();
        let Some(share) = share.filter(|s| [s.start, s.end] == part.manifest.episodes) else {
            let why = format!("the manifest's episodes {:?} are not its share", part.manifest.episodes);
            return Err(rows_error(why));
        };
        if let Some(first) = &owner[shard.k - 1] {
            return Err(CoverError::Twice { shard, first: first.clone(), second: part.dir });
        }
        owner[shard.k - 1] = Some(part.dir.clone());
        let count = part.rows.len();
        for (i, v) in part.rows {
            if !share.contains(&i) || values[i].is_some() {
                return Err(rows_error(format!("episode {i} is not in its share {share:?} or appears twice")));
            }
            values[i] = Some(v);
        }
        if count != share.len() {
            return Err(rows_error(format!("{count} rows for {} episodes", share.len())));
        }
    }
    if let Some(k) = owner.iter().position(Option::is_none) {
        return Err(CoverError::Missing { shard: Shard { k: k + 1, n } });
    }
    // Every shard held its whole share and the shares cover 0..episodes.
    Ok(values.into_iter().map(Option::unwrap_or_default).collect())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn k_of_n_is_read_and_anything_else_is_refused_with_a_reason() {
        assert_eq!("2/5".parse::<Shard>(), Ok(Shard { k: 2, n: 5 }));
        assert_eq!("1/1".parse::<Shard>(), Ok(Shard { k: 1, n: 1 }));
        for (wrong, says) in [
            ("0/2", "K of K/N must be 1 to N = 2, got 0"),
            ("3/2", "K of K/N must be 1 to N = 2, got 3"),
            ("1/0", "N of K/N must be at least 1"),
            ("a/b", "K of K/N must be a whole number"),
            ("1/b", "N of K/N must be a whole number"),
            ("2", "expected K/N"),
            ("-1/2", "whole number"),
        ] {
            let e = wrong.parse::<Shard>().unwrap_err();
            assert!(e.contains(says), "{wrong}: {e}");
        }
    }

    #[test]
    fn the_shares_are_contiguous_blocks_that_cover_every_episode_once() {
        for episodes in 1..40 {
            for n in 1..=episodes {
                let shares: Vec<Range<usize>> = (1..=n).map(|k| Shard { k, n }.share(episodes).unwrap()).collect();
                assert_eq!(shares[0].start, 0);
                assert_eq!(shares[n - 1].end, episodes);
                for w in shares.windows(2) {
                    assert_eq!(w[0].end, w[1].start, "{episodes} episodes, {n} shards");
                }
                let (min, max) = (shares.iter().map(|s| s.len()).min(), shares.iter().map(|s| s.len()).max());
                assert!(min >= Some(1) && max <= min.map(|m| m + 1), "{episodes}/{n}: {shares:?}");
            }
            assert_eq!(Shard { k: 1, n: episodes + 1 }.share(episodes), None);
        }
        assert_eq!(Shard { k: 2, n: 3 }.share(8), Some(2..5));
    }

    fn setup() -> Setup {
        Setup {
            shards: 2,
            coordfield: "0.1.0".into(),
            protocol: 6,
            scenario: "default".into(),
            scenario_fingerprint: fingerprint("x"),
            uavs: 6,
            duration_s: 40.0,
            rounds: 2,
            seed_base: 5,
            mode: "inproc".into(),
            radio: false,
            variants: ["coordfield", "hungarian"]
                .map(|n| VariantSetup { name: n.into(), scenario_fingerprint: fingerprint("x") })
                .into(),
            params: None,
            metrics: vec!["a".into(), "b".into()],
        }
    }

    #[test]
    fn rows_read_back_to_the_same_bits_and_bad_rows_are_named_by_line() {
        let text = "algorithm,round,seed,a,b\nhungarian,1,6,0.1,NaN\ncoordfield,0,5,-0,1e300\n";
        let sut = parse_rows(text, &setup()).unwrap();
        assert_eq!(sut.len(), 2);
        assert_eq!(sut[0].0, 3);
        assert_eq!(sut[0].1[0].to_bits(), 0.1f64.to_bits());
        assert!(sut[0].1[1].is_nan());
        assert_eq!((sut[1].0, sut[1].1[0].to_bits(), sut[1].1[1]), (0, (-0.0f64).to_bits(), 1e300));
        let x = 0.1 + 0.2;
        assert_eq!(
            parse_rows(&format!("algorithm,round,seed,a,b\ncoordfield,0,5,{x},{x}\n"), &setup()).unwrap()[0].1,
            [x, x]
        );
        for (wrong, says) in [
            ("algorithm,round,seed,a\n", "header"),
            ("algorithm,round,seed,a,b\ncbba,0,5,1,1\n", "line 2: \"cbba\""),
            ("algorithm,round,seed,a,b\ncoordfield,2,7,1,1\n", "round \"2\""),
            ("algorithm,round,seed,a,b\ncoordfield,1,5,1,1\n", "seed \"5\", not 6"),
            ("algorithm,round,seed,a,b\ncoordfield,0,5,1,x\n", "\"x\" is not a number"),
            ("algorithm,round,seed,a,b\ncoordfield,0,5,1\n", "line 2 has 4 cells, not 5"),
        ] {
            let e = parse_rows(wrong, &setup()).unwrap_err();
            assert!(e.contains(says), "{wrong}: {e}");
        }
    }

    fn part(dir: &str, k: usize, episodes: Range<usize>) -> Part {
        let manifest = Manifest {
            format: FORMAT.into(),
            shard: k,
            episodes: [episodes.start, episodes.end],
            jobs: 1,
            wall_time_s: 0.0,
            bench: setup(),
        };
        Part { dir: dir.into(), manifest, rows: episodes.map(|i| (i, vec![i as f64])).collect() }
    }

    #[test]
    fn shards_assemble_in_queue_order_and_a_missing_twice_given_or_short_shard_is_named() {
        let sut = assemble(vec![part("b", 2, 2..4), part("a", 1, 0..2)], 4).unwrap();
        assert_eq!(sut, [[0.0], [1.0], [2.0], [3.0]]);
        let missing = assemble(vec![part("a", 1, 0..2)], 4).unwrap_err();
        assert_eq!(missing.to_string(), "shard 2/2 is missing: the merge needs every shard 1/2 to 2/2");
        let twice = assemble(vec![part("a", 1, 0..2), part("c", 1, 0..2)], 4).unwrap_err();
        assert_eq!(twice.to_string(), "shard 1/2 is given twice: a and c");
        let mut short = part("b", 2, 2..4);
        short.rows.pop();
        let e = assemble(vec![part("a", 1, 0..2), short], 4).unwrap_err();
        assert!(e.to_string().starts_with("b: its rounds.csv does not hold exactly the episodes of shard 2/2"), "{e}");
        let mut foreign = part("b", 2, 2..4);
        foreign.rows[0].0 = 1;
        assert!(matches!(assemble(vec![part("a", 1, 0..2), foreign], 4), Err(CoverError::Rows { .. })));
    }

    #[test]
    fn setups_that_differ_are_told_apart_by_their_first_differing_key() {
        let a = setup();
        assert_eq!(difference(&a, &a.clone()), None);
        let b = Setup { rounds: 4, ..setup() };
        assert_eq!(difference(&a, &b).as_deref(), Some("rounds 2 vs 4"));
        assert_eq!(fingerprint(""), "cbf29ce484222325");
        assert_ne!(fingerprint("a"), fingerprint("b"));
    }
}

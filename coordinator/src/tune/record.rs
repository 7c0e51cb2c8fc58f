//! What a search leaves: the tuned parameter file (`<algorithm>.toml`, the best trial's
//! keys under a header that says how they were found) and the record of every trial
//! (`<algorithm>-search.csv` and `.json`: parameters, per-seed CR and CE, objective).

use citymap::scenario::Algorithm;
use serde_json::{Value, json};

use super::space::Dim;
use super::{best, params_of};

/// One trial's parameters and what its episodes scored.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// One value per dimension of the space.
    pub values: Vec<f64>,
    /// Per tuning seed: (seed, CR, CE).
    pub episodes: Vec<(u64, f64, f64)>,
    pub objective: f64,
}

/// A finished search of one algorithm.
#[derive(Debug, Clone, PartialEq)]
pub struct Search {
    pub algorithm: Algorithm,
    pub space: Vec<Dim>,
    pub trials: Vec<Trial>,
    pub seeds: Vec<u64>,
    pub search_seed: u64,
    /// The scenario's name, fleet size and length.
    pub scenario: String,
    pub uavs: usize,
    pub duration_s: f64,
    /// The command line that ran the search.
    pub command: String,
    /// Only some of the declared keys were searched (`--keys`).
    pub subset: bool,
}

/// The objective, as the records say it.
pub const OBJECTIVE: &str = "mean over the tuning seeds of (completion_rate + coverage_efficiency) / 2";

impl Search {
    /// The index of the best trial (the highest objective, ties to the earlier).
    pub fn best(&self) -> Option<usize> {
        best(&self.trials.iter().map(|t| t.objective).collect::<Vec<_>>())
    }

    /// The tuned parameter file: the best trial's keys, after a header comment.
    pub fn tuned_toml(&self) -> String {
        let b = self.best().unwrap_or(0);
        let trial = &self.trials[b];
        let default = self.trials.first().map_or(f64::NAN, |t| t.objective);
        let mut s = format!("# coordfield tune: the tuned parameters of {}.\n", self.algorithm.name());
        let (k1, k2) = super::stages(self.trials.len());
        s.push_str(&format!(
            "# Search: Latin hypercubes over {} {}declared parameters, K = {} trials: {k1} over the whole ranges \
             (trial 0 = the defaults), then {k2} in a box of half of each range around the best of those; search \
             seed {} (mixed with the algorithm's name).\n",
            self.space.len(),
            if self.subset { "of the " } else { "" },
            self.trials.len(),
            self.search_seed
        ));
        s.push_str(&format!(
            "# Tuning seeds: {} of scenario \"{}\" ({} UAVs, {} s).\n",
            seeds_text(&self.seeds),
            self.scenario,
            self.uavs,
            self.duration_s
        ));
        s.push_str(&format!(
            "# Objective ({OBJECTIVE}): {:.4} (trial {b}; the defaults: {default:.4}).\n",
            trial.objective
        ));
        s.push_str(&format!("# Command: {}\n\n", self.command));
        s.push_str(&params_of(&self.space, &trial.values).to_toml());
        s
    }

    /// The CSV record: one row per trial (`trial`, each key, `cr_<seed>` and `ce_<seed>` per
    /// seed, `objective`, `best`).
    pub fn csv(&self) -> String {
        let best = self.best();
        let mut header: Vec<String> = vec!["trial".into()];
        header.extend(self.space.iter().map(|d| d.key.to_owned()));
        for s in &self.seeds {
            header.push(format!("cr_{s}"));
            header.push(format!("ce_{s}"));
        }
        header.extend(["objective".into(), "best".into()]);
        let rows = self.trials.iter().enumerate().map(|(i, t)| {
            let mut row = vec![i.to_string()];
            row.extend(t.values.iter().map(f64::to_string));
            for (_, cr, ce) in &t.episodes {
                row.push(cr.to_string());
                row.push(ce.to_string());
            }
            row.push(t.objective.to_string());
            row.push(u8::from(best == Some(i)).to_string());
            row
        });
        let header: Vec<&str> = header.iter().map(String::as_str).collect();
        world::table::csv_text(&header, rows)
    }

    /// The parameters of trial `i` as a JSON object keyed by key path.
    fn params_json(&self, i: usize) -> Value {
        let t = &self.trials[i];
        Value::Object(self.space.iter().zip(&t.values).map(|(d, v)| (d.key.to_owned(), number(d, *v))).collect())
    }

    /// The summary of the search (the `tune --json` entry of this algorithm).
    pub fn summary(&self) -> Value {
        let b = self.best();
        json!({
            "dimensions": self.space.len(),
            "trials": self.trials.len(),
            "best_trial": b,
            "objective": b.map(|b| self.trials[b].objective),
            "default_objective": self.trials.first().map(|t| finite(t.objective)),
            "params": b.map(|b| self.params_json(b)),
        })
    }

    /// The JSON record: the search, the space, and every trial.
    pub fn json(&self) -> Value {
        let space: Vec<Value> = self
            .space
            .iter()
            .zip(self.trials.first().map(|t| t.values.as_slice()).unwrap_or_default())
            .map(|(d, v)| json!({"key": d.key, "lo": d.lo, "hi": d.hi, "scale": d.scale.name(), "default": number(d, *v)}))
            .collect();
        let trials: Vec<Value> = self
            .trials
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let episodes: Vec<Value> = t
                    .episodes
                    .iter()
                    .map(|(s, cr, ce)| json!({"seed": s, "completion_rate": finite(*cr), "coverage_efficiency": finite(*ce)}))
                    .collect();
                json!({"trial": i, "params": self.params_json(i), "episodes": episodes, "objective": finite(t.objective)})
            })
            .collect();
        json!({
            "algorithm": self.algorithm.name(),
            "method": "latin-hypercube, two stages: the whole ranges, then half of each range around the first stage's best",
            "stages": super::stages(self.trials.len()),
            "search_seed": self.search_seed,
            "seeds": self.seeds,
            "scenario": self.scenario,
            "uavs": self.uavs,
            "duration_s": self.duration_s,
            "objective": OBJECTIVE,
            "subset_of_declared_keys": self.subset,
            "command": self.command,
            "space": space,
            "best_trial": self.best(),
            "trials": trials,
        })
    }
}

/// A value of `d` as JSON (an integer for an integer dimension).
fn number(d: &Dim, v: f64) -> Value {
    match super::toml_value(d, v) {
        toml::Value::Integer(i) => json!(i),
        _ => json!(finite(v)),
    }
}

/// `None` (JSON null) for a value that is not a number.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Seeds as a reader writes them: `1-8` for a run, else a comma list.
pub fn seeds_text(seeds: &[u64]) -> String {
    let run = seeds.windows(2).all(|w| w[1] == w[0] + 1);
    match seeds {
        [] => String::new(),
        [one] => one.to_string(),
        [first, .., last] if run => format!("{first}-{last}"),
        _ => seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(","),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::super::space::space_of;
    use super::*;

    fn sut() -> Search {
        let space: Vec<Dim> = space_of(Algorithm::Hungarian).into_iter().take(2).collect();
        let trial = |v: [f64; 2], scores: [(f64, f64); 2]| Trial {
            values: v.to_vec(),
            episodes: vec![(1, scores[0].0, scores[0].1), (2, scores[1].0, scores[1].1)],
            objective: super::super::objective(&scores),
        };
        Search {
            algorithm: Algorithm::Hungarian,
            space,
            trials: vec![
                trial([5.0, 300.0], [(0.8, 0.6), (0.9, 0.7)]),
                trial([2.5, 120.0], [(0.9, 0.7), (0.9, 0.8)]),
                trial([9.0, 800.0], [(0.9, 0.8), (0.9, 0.7)]),
            ],
            seeds: vec![1, 2],
            search_seed: 1,
            scenario: "default".into(),
            uavs: 20,
            duration_s: 600.0,
            command: "coordfield tune --algorithm hungarian --trials 3 --seeds 1-2".into(),
            subset: true,
        }
    }

    #[test]
    fn the_tuned_file_holds_the_best_trial_under_a_header_and_reads_back() {
        let s = sut();
        assert_eq!(s.best(), Some(1), "trials 1 and 2 tie; the earlier wins");
        let text = s.tuned_toml();
        assert!(text.lines().take(5).all(|l| l.starts_with("# ")), "{text}");
        assert!(text.contains("hungarian") && text.contains("seeds: 1-2") && text.contains("--trials 3"), "{text}");
        let back = crate::params::Params::parse(&text).unwrap();
        assert_eq!(back.get("planner.replan_s"), Some(&toml::Value::Float(2.5)));
        assert_eq!(back.get("planner.horizon_s"), Some(&toml::Value::Float(120.0)));
    }

    #[test]
    fn the_records_hold_every_trial_with_its_per_seed_scores() {
        let s = sut();
        let csv = s.csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0], "trial,planner.replan_s,planner.horizon_s,cr_1,ce_1,cr_2,ce_2,objective,best");
        assert!(lines[2].starts_with("1,2.5,120,0.9,0.7,0.9,0.8,") && lines[2].ends_with(",1"), "{}", lines[2]);
        let doc = s.json();
        assert_eq!(doc["trials"].as_array().unwrap().len(), 3);
        assert_eq!(doc["trials"][2]["episodes"][1]["coverage_efficiency"], 0.7);
        assert_eq!(doc["space"][0]["default"], 5.0);
        assert_eq!(doc["best_trial"], 1);
        assert_eq!(s.summary()["params"]["planner.horizon_s"], 120.0);
    }

    #[test]
    fn seeds_read_as_a_range_when_they_are_one() {
        assert_eq!(seeds_text(&[1, 2, 3]), "1-3");
        assert_eq!(seeds_text(&[4]), "4");
        assert_eq!(seeds_text(&[1, 3]), "1,3");
    }
}

//! The declared parameter ranges of every algorithm, in one place: what `coordfield tune`
//! searches and what a parameter file may set ([`crate::params`]). The keys are scenario key
//! paths (the names of `PARAMS-14`, fixed for the whole team); each range contains the
//! built-in default and is linear, logarithmic (for a gain or rate that acts by its order of
//! magnitude) or integer.
//!
//! The guide's table (`docs/guide/tuning.md`) is [`markdown_table`], printed by
//! `coordfield tune --list`; a test keeps the two equal.

use citymap::scenario::{Algorithm, Scenario};

/// How a range is searched: a unit coordinate `u ∈ [0, 1)` becomes a value by [`Dim::value`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    /// `lo + u (hi − lo)`.
    Linear,
    /// `lo (hi / lo)^u` (`lo > 0`).
    Log,
    /// The integers `lo ..= hi`, each the same share of the unit interval.
    Integer,
}

impl Scale {
    /// The name in tables and search records.
    pub fn name(self) -> &'static str {
        match self {
            Scale::Linear => "linear",
            Scale::Log => "log",
            Scale::Integer => "integer",
        }
    }
}

/// One dimension of a search: a scenario key and its range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dim {
    /// The scenario key path (`field.k`, `planner.replan_s`).
    pub key: &'static str,
    pub lo: f64,
    pub hi: f64,
    pub scale: Scale,
    /// What the key does, for the table.
    pub what: &'static str,
}

/// Significant digits a continuous value is rounded to (what is written is what ran).
pub const DIGITS: i32 = 4;

impl Dim {
    /// The value at unit coordinate `u` (clamped to `[0, 1)`), rounded to [`DIGITS`]
    /// significant digits (integers exact), within `[lo, hi]`.
    pub fn value(&self, u: f64) -> f64 {
        let u = if u.is_finite() { u.clamp(0.0, 1.0 - f64::EPSILON) } else { 0.0 };
        let v = match self.scale {
            Scale::Linear => self.lo + u * (self.hi - self.lo),
            Scale::Log => self.lo * (self.hi / self.lo).powf(u),
            Scale::Integer => return (self.lo + (u * (self.hi - self.lo + 1.0)).floor()).min(self.hi),
        };
        round_significant(v, DIGITS).clamp(self.lo, self.hi)
    }

    /// The unit coordinate of value `v` (the inverse of [`Self::value`], clamped to
    /// `[0, 1]`; an integer's coordinate is the middle of its share).
    pub fn unit_of(&self, v: f64) -> f64 {
        let u = match self.scale {
            Scale::Linear => (v - self.lo) / (self.hi - self.lo),
            Scale::Log => (v / self.lo).ln() / (self.hi / self.lo).ln(),
            Scale::Integer => (v - self.lo + 0.5) / (self.hi - self.lo + 1.0),
        };
        if u.is_finite() { u.clamp(0.0, 1.0) } else { 0.0 }
    }

    /// Is `v` within the range?
    pub fn contains(&self, v: f64) -> bool {
        (self.lo..=self.hi).contains(&v) && (self.scale != Scale::Integer || v.fract() == 0.0)
    }
}

/// `v` rounded to `digits` significant digits.
pub fn round_significant(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

const fn dim(key: &'static str, lo: f64, hi: f64, scale: Scale, what: &'static str) -> Dim {
    Dim { key, lo, hi, scale, what }
}

/// CoordField: the keys of the field that decide which task a UAV goes for (DESIGN.md §3).
/// The rest of `[field]` (`k`, `nu`, `kappa`, `density_h`, `r0`, `gamma_gain`,
/// `separation_m`, `slow_radius`, `commit_margin`, `replan_ticks`) is the **shared execution
/// layer**: every allocator's UAVs fly with it (fluid step, vortices, separation, capture),
/// so tuning it for one algorithm alone would tilt the comparison (DESIGN.md §6). It is
/// not tuned for anyone: [`SHARED_EXECUTION`].
const FIELD: [Dim; 4] = [
    dim("field.sigma", 75.0, 300.0, Scale::Linear, "influence radius σ of a point task (m)"),
    dim("field.idle_spread_m", 100.0, 400.0, Scale::Linear, "idle UAVs spread to this spacing (m)"),
    dim("field.patrol_cell_weight", 0.05, 0.6, Scale::Log, "a sweep cell's share of its area's urgency"),
    dim("field.tail_s", 0.0, 200.0, Scale::Linear, "a point task's pull beyond σ falls by e per this many s of flight"),
];

/// The keys of the shared execution layer, fixed at their defaults for every algorithm.
pub const SHARED_EXECUTION: [&str; 10] = [
    "field.k",
    "field.nu",
    "field.kappa",
    "field.density_h",
    "field.r0",
    "field.gamma_gain",
    "field.separation_m",
    "field.slow_radius",
    "field.commit_margin",
    "field.replan_ticks",
];

/// Every centralized planner (A*, ACO, GWO, WOA, Hungarian): when and how far it plans.
const PLANNER: [Dim; 3] = [
    dim("planner.replan_s", 1.0, 15.0, Scale::Linear, "re-plan at least this often (s)"),
    dim("planner.horizon_s", 60.0, 900.0, Scale::Log, "horizon of the waiting cost (s)"),
    dim("planner.keep_s", 0.0, 60.0, Scale::Linear, "keep-bonus of a UAV's current assignment (s of travel)"),
];

/// ACO's own keys.
const ACO: [Dim; 5] = [
    dim("planner.aco_ants", 5.0, 40.0, Scale::Integer, "ants per iteration"),
    dim("planner.aco_iterations", 10.0, 60.0, Scale::Integer, "iterations per re-plan"),
    dim("planner.aco_alpha", 0.5, 3.0, Scale::Linear, "pheromone exponent α"),
    dim("planner.aco_beta", 0.5, 5.0, Scale::Linear, "heuristic exponent β"),
    dim("planner.aco_rho", 0.02, 0.5, Scale::Log, "evaporation rate ρ"),
];

/// GWO's own keys.
const GWO: [Dim; 2] = [
    dim("planner.gwo_wolves", 5.0, 40.0, Scale::Integer, "pack size"),
    dim("planner.gwo_iterations", 10.0, 80.0, Scale::Integer, "iterations per re-plan"),
];

/// WOA's own keys.
const WOA: [Dim; 2] = [
    dim("planner.woa_whales", 5.0, 40.0, Scale::Integer, "pod size"),
    dim("planner.woa_iterations", 10.0, 80.0, Scale::Integer, "iterations per re-plan"),
];

/// CBBA (`[cbba]`).
const CBBA: [Dim; 2] = [
    dim("cbba.bundle_len", 1.0, 6.0, Scale::Integer, "most tasks in one bundle"),
    dim("cbba.discount_per_s", 0.9, 0.999, Scale::Linear, "score discount per second of arrival time"),
];

/// Lloyd coverage (`[lloyd]`).
const LLOYD: [Dim; 2] = [
    dim("lloyd.reach_share", 0.15, 0.8, Scale::Linear, "share of the radio range a Voronoi cell reaches"),
    dim("lloyd.point_sigma_m", 20.0, 150.0, Scale::Linear, "spread of a point task's density (m)"),
];

/// The declared parameters of `algorithm`, in search order.
pub fn space_of(algorithm: Algorithm) -> Vec<Dim> {
    let own: &[Dim] = match algorithm {
        Algorithm::Coordfield => return FIELD.to_vec(),
        Algorithm::Cbba => return CBBA.to_vec(),
        Algorithm::Lloyd => return LLOYD.to_vec(),
        Algorithm::Astar | Algorithm::Hungarian => &[],
        Algorithm::Aco => &ACO,
        Algorithm::Gwo => &GWO,
        Algorithm::Woa => &WOA,
    };
    PLANNER.iter().chain(own).copied().collect()
}

/// Is `key` a declared parameter of some algorithm?
pub fn is_declared(key: &str) -> bool {
    Algorithm::ALL.iter().any(|a| space_of(*a).iter().any(|d| d.key == key))
}

/// The value of `key` in `sc` (its built-in or file default), if this build's scenario has
/// the key.
pub fn default_in(sc: &Scenario, key: &str) -> Option<f64> {
    let table = toml::Table::try_from(sc).ok()?;
    match crate::params::lookup(&table, key)? {
        toml::Value::Float(v) => Some(*v),
        toml::Value::Integer(v) => Some(*v as f64),
        _ => None,
    }
}

/// The table of every algorithm's declared ranges (Markdown), with the built-in defaults.
pub fn markdown_table() -> String {
    let builtin = Scenario::builtin();
    let mut s =
        String::from("| algorithm | dims | key | range | scale | default | what |\n|---|---|---|---|---|---|---|\n");
    for a in Algorithm::ALL {
        let space = space_of(a);
        for (i, d) in space.iter().enumerate() {
            let (name, n) = if i == 0 { (a.name().to_owned(), space.len().to_string()) } else { Default::default() };
            let default =
                default_in(&builtin, d.key).map_or_else(|| "(not in this build)".to_owned(), |v| v.to_string());
            s.push_str(&format!(
                "| {name} | {n} | `{}` | {} – {} | {} | {default} | {} |\n",
                d.key,
                d.lo,
                d.hi,
                d.scale.name(),
                d.what
            ));
        }
    }
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn every_range_is_well_formed_and_holds_the_built_in_default_where_the_schema_has_the_key() {
        let builtin = Scenario::builtin();
        for a in Algorithm::ALL {
            let sut = space_of(a);
            assert!(!sut.is_empty(), "{}", a.name());
            let mut keys: Vec<&str> = sut.iter().map(|d| d.key).collect();
            keys.dedup();
            assert_eq!(keys.len(), sut.len(), "{}: a key twice", a.name());
            for d in &sut {
                assert!(d.lo < d.hi && d.lo.is_finite() && d.hi.is_finite(), "{}", d.key);
                if d.scale == Scale::Log {
                    assert!(d.lo > 0.0, "{}: a log range must be positive", d.key);
                }
                if let Some(v) = default_in(&builtin, d.key) {
                    assert!(d.contains(v), "{}: the default {v} lies outside {} – {}", d.key, d.lo, d.hi);
                }
            }
        }
    }

    #[test]
    fn the_keys_that_exist_today_are_found_in_the_built_in_scenario() {
        let builtin = Scenario::builtin();
        assert_eq!(default_in(&builtin, "field.k"), Some(2.0));
        assert_eq!(default_in(&builtin, "planner.replan_s"), Some(5.0));
        assert_eq!(default_in(&builtin, "field.nope"), None);
        assert!(is_declared("planner.horizon_s") && is_declared("lloyd.reach_share"));
        assert!(!is_declared("tasks.aging_per_s") && !is_declared("seed"));
    }

    #[test]
    fn no_algorithm_tunes_the_shared_execution_layer() {
        for a in Algorithm::ALL {
            for d in space_of(a) {
                assert!(!SHARED_EXECUTION.contains(&d.key), "{} tunes the shared {}", a.name(), d.key);
            }
        }
        let builtin = Scenario::builtin();
        for key in SHARED_EXECUTION {
            assert!(default_in(&builtin, key).is_some(), "{key} is not a scenario key");
        }
    }

    #[test]
    fn unit_coordinates_map_into_the_range_monotonically() {
        for d in FIELD.iter().chain(&PLANNER).chain(&ACO).chain(&CBBA) {
            let mut last = f64::NEG_INFINITY;
            for i in 0..=100 {
                let v = d.value(f64::from(i) / 100.0);
                assert!(d.contains(v), "{}: {v}", d.key);
                assert!(v >= last, "{}: not monotone at {i}", d.key);
                last = v;
            }
            assert_eq!(d.value(0.0), d.lo, "{}", d.key);
        }
        let ants = ACO[0];
        assert_eq!((ants.value(0.0), ants.value(0.999_999)), (5.0, 40.0));
        assert_eq!(round_significant(123.456_7, 4), 123.5);
        assert_eq!(round_significant(0.012_345_6, 4), 0.012_35);
    }

    #[test]
    fn the_tuning_guide_holds_the_table_that_tune_list_prints() {
        let guide = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/guide/tuning.md")).unwrap();
        assert!(
            guide.contains(&markdown_table()),
            "docs/guide/tuning.md is out of date: paste the output of `coordfield tune --list` into it"
        );
    }
}

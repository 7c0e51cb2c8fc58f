//! Options several subcommands share, each defined once: the scenario and its overrides
//! ([`ScenarioArgs`]), the allocation algorithm ([`AlgorithmArg`]) and the process layout
//! ([`Mode`]). `--json` is [`crate::output::OutputArgs`].
//!
//! A subcommand that has no use for one of the overrides hides it in its help
//! (`#[command(mut_arg("duration", |a| a.hide(true)))]`) and refuses it
//! ([`ScenarioArgs::refuse`]), so that no option is silently ignored.

use std::path::PathBuf;

use anyhow::Result;
use citymap::scenario::{Algorithm, Num, Scenario};
use clap::ValueEnum;
use clap::builder::PossibleValue;

use crate::output::bad;

/// Which scenario, and the command line's overrides of it.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct ScenarioArgs {
    /// Scenario file (TOML); the built-in default when absent.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Number of UAVs (the fleet's type shares are kept).
    #[arg(long)]
    pub uavs: Option<usize>,
    /// Seed of the city, traffic and events.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Episode length in seconds of simulated time.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
}

/// One of the overrides of [`ScenarioArgs`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Override {
    Uavs,
    Seed,
    Duration,
}

impl ScenarioArgs {
    /// The scenario: the file (or the built-in one), then the overrides, then validation.
    /// An unreadable or invalid file and an out-of-range override are bad input naming it.
    pub fn load(&self) -> Result<Scenario> {
        let mut sc = match &self.scenario {
            Some(p) => {
                let text =
                    ipc_types::files::read_text_capped(p, "scenario", citymap::scenario::MAX_SCENARIO_BYTES as u64)
                        .map_err(|e| bad(e.to_string()))?;
                Scenario::parse(&text).map_err(|e| bad(format!("scenario {}: {e}", p.display())))?
            }
            None => Scenario::builtin(),
        };
        if let Some(n) = self.uavs {
            if n == 0 || n > ipc_types::MAX_UAVS {
                return Err(bad(format!("--uavs must be 1 to {}, got {n}", ipc_types::MAX_UAVS)));
            }
            sc.set_uavs(n);
        }
        if let Some(s) = self.seed {
            sc.seed = s;
        }
        if let Some(d) = self.duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(bad(format!("--duration must be a positive number of seconds, got {}", Num(d))));
            }
            sc.duration_s = d;
        }
        sc.validate(None).map_err(|e| self.blame(e))?;
        Ok(sc)
    }

    /// An invalid resolved scenario as bad input: a value the command line overrode is named
    /// by its flag, anything else by the file.
    fn blame(&self, e: citymap::scenario::ScenarioError) -> anyhow::Error {
        use citymap::scenario::ScenarioError;
        match (&e, self.duration) {
            (ScenarioError::Invalid { key, reason, .. }, Some(d)) if key.to_string() == "duration_s" => {
                bad(format!("--duration {}: {reason}", Num(d)))
            }
            _ => match &self.scenario {
                Some(p) => bad(format!("scenario {}: {e}", p.display())),
                None => bad(format!("the built-in scenario: {e}")),
            },
        }
    }

    /// Bad input when `command` was given one of the `unused` overrides (`why` says what it
    /// does instead).
    pub fn refuse(&self, command: &str, unused: &[Override], why: &str) -> Result<()> {
        for o in unused {
            let (given, flag) = match o {
                Override::Uavs => (self.uavs.is_some(), "--uavs"),
                Override::Seed => (self.seed.is_some(), "--seed"),
                Override::Duration => (self.duration.is_some(), "--duration"),
            };
            if given {
                return Err(bad(format!("{command} does not take {flag}: {why}")));
            }
        }
        Ok(())
    }
}

/// The scenario of a command that reads only its city (`parse`, `parse-bench`, `map`):
/// [`ScenarioArgs`] with `--uavs` and `--duration` hidden and refused.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
#[command(
    mut_arg("scenario", |a| a.help("Scenario file (TOML) whose city to use; the built-in default when absent")),
    mut_arg("seed", |a| a.help("City seed (default: the scenario's)")),
    mut_arg("uavs", |a| a.hide(true)),
    mut_arg("duration", |a| a.hide(true))
)]
pub struct CityArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
}

impl CityArgs {
    /// The scenario whose city `command` reads ([`ScenarioArgs::load`]).
    pub fn load(&self, command: &str) -> Result<Scenario> {
        self.scenario.refuse(command, &[Override::Uavs, Override::Duration], "only the scenario's city matters")?;
        self.scenario.load()
    }
}

/// The allocation algorithm on the command line: a clap value of [`Algorithm`], with its
/// names ([`Algorithm::name`], those of CONTRACT.md) in its order ([`Algorithm::ALL`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AlgorithmArg(pub Algorithm);

impl AlgorithmArg {
    /// Every algorithm, in report order.
    const ALL: [AlgorithmArg; Algorithm::ALL.len()] = {
        let mut all = [AlgorithmArg(Algorithm::Coordfield); Algorithm::ALL.len()];
        let mut i = 0;
        while i < all.len() {
            all[i] = AlgorithmArg(Algorithm::ALL[i]);
            i += 1;
        }
        all
    };

    /// The algorithm, if this build can run it (bad input naming what it has otherwise).
    pub fn available(self) -> Result<Algorithm> {
        let available = available_algorithms();
        if available.contains(&self.0) {
            return Ok(self.0);
        }
        let names: Vec<&str> = available.iter().map(|a| a.name()).collect();
        Err(bad(format!("algorithm {:?} is not built yet; this build has: {}", self.0.name(), names.join(", "))))
    }

    /// The algorithm of a command-line name (`None` for an unknown name).
    pub fn from_name(name: &str) -> Option<Self> {
        <Self as ValueEnum>::from_str(name, false).ok()
    }
}

impl ValueEnum for AlgorithmArg {
    fn value_variants<'a>() -> &'a [Self] {
        &Self::ALL
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.0.name()))
    }
}

/// Algorithms this build can run (a centralized one needs its allocator in `planner`).
pub fn available_algorithms() -> Vec<Algorithm> {
    Algorithm::ALL
        .into_iter()
        .filter(|a| !a.is_centralized() || crate::planner::allocator_for(*a, &Default::default()).is_some())
        .collect()
}

/// How the processes of an episode are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// One OS process per UAV plus the world process, over iceoryx2.
    Process,
    /// The same world and agent code in this process, without IPC.
    Inproc,
}

impl Mode {
    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Process => "process",
            Mode::Inproc => "inproc",
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;
    use crate::output::BadInput;

    #[test]
    fn the_command_line_algorithms_are_the_scenario_algorithms_with_their_names() {
        let sut: Vec<AlgorithmArg> = AlgorithmArg::value_variants().to_vec();
        assert_eq!(sut.iter().map(|a| a.0).collect::<Vec<_>>(), Algorithm::ALL);
        for a in sut {
            let name = a.to_possible_value().unwrap().get_name().to_owned();
            assert_eq!(name, a.0.name());
            assert_eq!(AlgorithmArg::from_name(&name), Some(a));
        }
        assert_eq!(AlgorithmArg::from_name("magic"), None);
        assert_eq!(AlgorithmArg(Algorithm::Hungarian).available().unwrap(), Algorithm::Hungarian);
    }

    #[test]
    fn the_mode_names_are_the_command_line_names() {
        for m in Mode::value_variants() {
            assert_eq!(m.to_possible_value().unwrap().get_name(), m.name());
        }
    }

    fn sut(uavs: Option<usize>, seed: Option<u64>, duration: Option<f64>) -> ScenarioArgs {
        ScenarioArgs { scenario: None, uavs, seed, duration }
    }

    #[test]
    fn without_overrides_the_built_in_scenario_is_loaded_as_it_is() {
        assert_eq!(sut(None, None, None).load().unwrap(), Scenario::builtin());
    }

    #[test]
    fn overrides_replace_what_the_scenario_file_says() {
        let dir = std::env::temp_dir().join(format!("cf-scenario-args-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("file.toml");
        let mut file = Scenario::builtin();
        file.seed = 11;
        file.duration_s = 90.0;
        std::fs::write(&path, file.to_toml()).unwrap();
        let from_file = ScenarioArgs { scenario: Some(path.clone()), ..Default::default() }.load().unwrap();
        assert_eq!((from_file.seed, from_file.duration_s), (11, 90.0));
        let overridden =
            ScenarioArgs { scenario: Some(path), uavs: Some(7), seed: Some(5), duration: Some(30.0) }.load().unwrap();
        assert_eq!((overridden.n_uavs(), overridden.seed, overridden.duration_s), (7, 5, 30.0));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn out_of_range_overrides_and_missing_files_are_bad_input_naming_them() {
        let cases = [
            (sut(Some(0), None, None), "--uavs"),
            (sut(Some(ipc_types::MAX_UAVS + 1), None, None), "--uavs"),
            (sut(None, None, Some(-1.0)), "--duration"),
            (sut(None, None, Some(f64::NAN)), "--duration"),
            (
                ScenarioArgs { scenario: Some("/nonexistent/s.toml".into()), ..Default::default() },
                "/nonexistent/s.toml",
            ),
        ];
        for (args, named) in cases {
            let e = args.load().unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some(), "{e}");
            assert!(e.to_string().contains(named), "{e}");
        }
    }

    #[test]
    fn an_override_a_command_does_not_use_is_refused_by_name() {
        let given = sut(None, Some(3), None);
        assert!(given.refuse("parse", &[Override::Uavs, Override::Duration], "only the city matters").is_ok());
        let e = given.refuse("bench", &[Override::Seed], "round r runs seed --seed-base + r").unwrap_err();
        assert!(e.downcast_ref::<BadInput>().is_some());
        assert_eq!(e.to_string(), "bench does not take --seed: round r runs seed --seed-base + r");
    }
}

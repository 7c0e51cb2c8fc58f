//! Parameter files (`bench --params`, `run --params`, written by `coordfield tune`): a
//! partial scenario in TOML, laid over a scenario key path by key path before the scenario
//! is parsed. `[planner]\nreplan_s = 3.0` changes `planner.replan_s` and nothing else; a
//! table merges into the scenario's table of the same name, any other value (a number, an
//! array) replaces the scenario's.
//!
//! The merged document goes through the scenario's own deserialisation and range checks, so
//! an unknown key (`[field] kk`) or a value out of range fails with the scenario's error;
//! [`Params::apply`] names the key path of the file that caused it, and its line.
//!
//! The core ([`Params`]) is pure; [`read`] and [`ParamsArg`] are the shell that reads files.

use std::path::{Path, PathBuf};

use anyhow::Result;
use citymap::scenario::{Algorithm, Scenario, ScenarioError};
use toml::{Table, Value};

use crate::output::bad;

/// A parsed parameter file: the keys it sets, and its text (for the lines of errors).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    table: Table,
    text: Option<String>,
}

/// Why a parameter file could not be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsError {
    /// The text is not TOML.
    #[error("line {line}: {message}")]
    Syntax { line: usize, message: String },
    /// The scenario refused the value this key of the file gave it (an unknown key, a value
    /// of the wrong type or out of range): the key path, its line in the file, the reason.
    #[error("key `{key}`{}: {reason}", .line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Refused { key: String, line: Option<usize>, reason: String },
    /// The scenario refused the keys of the file together (each alone was accepted).
    #[error("{0}")]
    Together(String),
    /// The scenario could not be written as a table (an internal failure).
    #[error("the scenario cannot be written as TOML: {0}")]
    Base(String),
}

impl Params {
    /// Parse the text of a parameter file.
    pub fn parse(text: &str) -> Result<Self, ParamsError> {
        let table: Table = toml::from_str(text).map_err(|e| {
            let at = e.span().map_or(0, |s| s.start).min(text.len());
            let line = text.as_bytes()[..at].iter().filter(|b| **b == b'\n').count() + 1;
            ParamsError::Syntax {
                line,
                message: e.message().lines().next().unwrap_or("invalid TOML").trim().to_owned(),
            }
        })?;
        Ok(Self { table, text: Some(text.to_owned()) })
    }

    /// The parameters of `(key path, value)` pairs (`"planner.replan_s"`): what `tune`
    /// writes.
    pub fn from_pairs<'a>(pairs: impl IntoIterator<Item = (&'a str, Value)>) -> Self {
        let mut table = Table::new();
        for (path, value) in pairs {
            let mut at = &mut table;
            let mut segs: Vec<&str> = path.split('.').collect();
            let last = segs.pop().unwrap_or_default();
            for s in segs {
                let entry = at.entry(s.to_owned()).or_insert_with(|| Value::Table(Table::new()));
                if !entry.is_table() {
                    *entry = Value::Table(Table::new());
                }
                let Value::Table(t) = entry else { unreachable!("made a table above") };
                at = t;
            }
            at.insert(last.to_owned(), value);
        }
        Self { table, text: None }
    }

    /// No keys at all.
    pub fn is_empty(&self) -> bool {
        self.table.is_empty()
    }

    /// Every key path the file sets to a value other than a table, in file order.
    pub fn keys(&self) -> Vec<String> {
        leaves(&self.table, "").into_iter().map(|(k, _)| k).collect()
    }

    /// The value at a key path (`"field.k"`).
    pub fn get(&self, path: &str) -> Option<&Value> {
        lookup(&self.table, path)
    }

    /// The file as TOML (tables and keys sorted).
    pub fn to_toml(&self) -> String {
        toml::to_string(&self.table).unwrap_or_default()
    }

    /// `base` with these parameters laid over it, parsed and checked as a scenario. An error
    /// names the key of this file the scenario refused.
    pub fn apply(&self, base: &Scenario) -> Result<Scenario, ParamsError> {
        let base_table = Table::try_from(base).map_err(|e| ParamsError::Base(e.to_string()))?;
        match merged_scenario(base_table.clone(), &self.table) {
            Ok(sc) => Ok(sc),
            Err(whole) => {
                // Which key? The first one the scenario refuses on its own.
                for (key, value) in leaves(&self.table, "") {
                    let one = Self::from_pairs([(key.as_str(), value.clone())]);
                    if let Err(reason) = merged_scenario(base_table.clone(), &one.table) {
                        let line = self.text.as_deref().and_then(|t| line_of(t, &key));
                        return Err(ParamsError::Refused { key, line, reason });
                    }
                }
                Err(ParamsError::Together(whole))
            }
        }
    }
}

/// `over` merged into `base`, deserialised and range-checked as a scenario; the scenario's
/// reason when it refuses.
fn merged_scenario(mut base: Table, over: &Table) -> Result<Scenario, String> {
    merge(&mut base, over);
    let sc: Scenario = base.try_into().map_err(|e: toml::de::Error| e.message().trim().to_owned())?;
    sc.validate(None).map_err(|e| reason_of(&e))?;
    Ok(sc)
}

/// The reason of a scenario error, without where it was (the file of the parameters has
/// other lines than the merged document).
fn reason_of(e: &ScenarioError) -> String {
    match e {
        ScenarioError::Invalid { reason, .. } => reason.clone(),
        other => {
            other.to_string().lines().rev().find(|l| l.chars().any(char::is_alphanumeric)).unwrap_or("").to_owned()
        }
    }
}

/// Lay `over` over `base`: tables merge key by key, every other value replaces.
pub fn merge(base: &mut Table, over: &Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// Every (key path, value) under `t` that is not a table, depth first in table order.
fn leaves(t: &Table, prefix: &str) -> Vec<(String, Value)> {
    let mut out = Vec::new();
    for (k, v) in t {
        let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            Value::Table(sub) => out.extend(leaves(sub, &path)),
            other => out.push((path, other.clone())),
        }
    }
    out
}

/// The value at a dotted key path.
pub fn lookup<'t>(t: &'t Table, path: &str) -> Option<&'t Value> {
    let mut segs = path.split('.');
    let mut at = t.get(segs.next()?)?;
    for s in segs {
        at = at.as_table()?.get(s)?;
    }
    Some(at)
}

/// The 1-based line of the value at `path` in the TOML `text`.
fn line_of(text: &str, path: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut segs = path.split('.');
    let mut at = doc.get_ref().get(segs.next()?)?;
    for s in segs {
        at = at.get_ref().get(s)?;
    }
    let start = at.span().start.min(text.len());
    Some(text.as_bytes()[..start].iter().filter(|b| **b == b'\n').count() + 1)
}

/// Read and parse the parameter file at `path`: bad input naming the file otherwise.
pub fn read(path: &Path) -> Result<Params> {
    let limit = citymap::scenario::MAX_SCENARIO_BYTES as u64;
    let text = ipc_types::files::read_text_capped(path, "params", limit).map_err(|e| bad(e.to_string()))?;
    Params::parse(&text).map_err(|e| bad(format!("params {}: {e}", path.display())))
}

/// `--params FILE|DIR`: one file for every algorithm, or a folder with `<algorithm>.toml`
/// for those it has.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamsArg {
    File(PathBuf, Params),
    Dir(PathBuf),
}

/// The parameters one algorithm runs with: the file they came from, and the keys.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    pub path: PathBuf,
    pub params: Params,
}

impl ParamsArg {
    /// `--params PATH`: a folder, or a file read and parsed now.
    pub fn open(path: &Path) -> Result<Self> {
        if path.is_dir() { Ok(Self::Dir(path.to_path_buf())) } else { Ok(Self::File(path.to_path_buf(), read(path)?)) }
    }

    /// The parameters of `algorithm`: the file, or `<DIR>/<algorithm>.toml` when the folder
    /// has it (`None` when it does not).
    pub fn for_algorithm(&self, algorithm: Algorithm) -> Result<Option<Applied>> {
        match self {
            Self::File(path, params) => Ok(Some(Applied { path: path.clone(), params: params.clone() })),
            Self::Dir(dir) => {
                let path = dir.join(format!("{}.toml", algorithm.name()));
                if !path.exists() {
                    return Ok(None);
                }
                Ok(Some(Applied { params: read(&path)?, path }))
            }
        }
    }
}

impl Applied {
    /// `base` with these parameters; bad input naming the file and the key otherwise. A file
    /// sets tuning parameters only ([`crate::tune::space::is_declared`]), never the problem
    /// (tasks, events, fleet, city, radio), so that no scenario parameter is tuned to one
    /// algorithm.
    pub fn apply(&self, base: &Scenario) -> Result<Scenario> {
        let sc = self.params.apply(base).map_err(|e| bad(format!("params {}: {e}", self.path.display())))?;
        if let Some(k) = self.params.keys().into_iter().find(|k| !crate::tune::space::is_declared(k)) {
            return Err(bad(format!(
                "params {}: key `{k}` is not a tuning parameter of any algorithm (docs/guide/tuning.md lists them)",
                self.path.display()
            )));
        }
        Ok(sc)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn the_overlay_sets_a_nested_key_and_nothing_else() {
        let base = Scenario::builtin();
        let sut = Params::parse("[field]\nk = 3.5\n\n[planner]\nreplan_s = 2\n").unwrap();
        let sc = sut.apply(&base).unwrap();
        assert_eq!(sc.field.k, 3.5);
        assert_eq!(sc.planner.replan_s, 2.0, "an integer is read as the float the key is");
        let mut expected = base.clone();
        expected.field.k = 3.5;
        expected.planner.replan_s = 2.0;
        assert_eq!(sc, expected);
        assert_eq!(sut.keys(), ["field.k", "planner.replan_s"]);
    }

    #[test]
    fn the_overlay_keeps_what_the_base_scenario_says_beyond_its_keys() {
        let mut base = Scenario::builtin();
        base.seed = 77;
        base.set_uavs(6);
        base.field.nu = 0.3;
        let sc = Params::parse("field.kappa = 12.0").unwrap().apply(&base).unwrap();
        assert_eq!((sc.seed, sc.n_uavs(), sc.field.nu, sc.field.kappa), (77, 6, 0.3, 12.0));
    }

    #[test]
    fn the_overlay_refuses_an_unknown_key_with_the_scenarios_error_naming_the_key_and_line() {
        let sut = Params::parse("[field]\nk = 3.0\nkk = 1.0\n").unwrap();
        let e = sut.apply(&Scenario::builtin()).unwrap_err();
        let ParamsError::Refused { key, line, reason } = &e else { panic!("{e:?}") };
        assert_eq!((key.as_str(), *line), ("field.kk", Some(3)));
        assert!(reason.contains("unknown field `kk`"), "{reason}");
        assert!(!e.to_string().contains('\n'), "one line: {e}");
    }

    #[test]
    fn the_overlay_refuses_a_value_the_scenario_rejects_naming_the_key() {
        for (text, key) in
            [("[field]\nsigma = -5.0\n", "field.sigma"), ("planner.replan_s = \"soon\"\n", "planner.replan_s")]
        {
            let e = Params::parse(text).unwrap().apply(&Scenario::builtin()).unwrap_err();
            assert!(matches!(&e, ParamsError::Refused { key: k, .. } if k == key), "{text}: {e:?}");
        }
    }

    #[test]
    fn a_file_that_is_not_toml_is_refused_with_its_line() {
        let e = Params::parse("[field]\nk = = 3\n").unwrap_err();
        assert!(matches!(e, ParamsError::Syntax { line: 2, .. }), "{e:?}");
    }

    #[test]
    fn pairs_become_nested_tables_that_read_back_as_the_same_parameters() {
        let sut = Params::from_pairs([
            ("planner.replan_s", Value::Float(4.5)),
            ("field.k", Value::Float(1.25)),
            ("planner.horizon_s", Value::Float(200.0)),
        ]);
        let text = sut.to_toml();
        assert!(text.contains("[planner]") && text.contains("[field]"), "{text}");
        let back = Params::parse(&text).unwrap();
        assert_eq!(back.get("planner.horizon_s"), Some(&Value::Float(200.0)));
        assert_eq!(back.get("field.k"), Some(&Value::Float(1.25)));
        assert_eq!(back.keys().len(), 3);
    }

    #[test]
    fn a_key_that_is_no_algorithms_tuning_parameter_is_bad_input_naming_the_file_and_key() {
        let sut = Applied { path: "p.toml".into(), params: Params::parse("[tasks]\naging_per_s = 0.02\n").unwrap() };
        let e = sut.apply(&Scenario::builtin()).unwrap_err();
        assert!(e.downcast_ref::<crate::output::BadInput>().is_some());
        assert!(e.to_string().contains("p.toml") && e.to_string().contains("tasks.aging_per_s"), "{e}");
        let ok = Applied { path: "p.toml".into(), params: Params::parse("[planner]\nreplan_s = 3.0\n").unwrap() };
        assert_eq!(ok.apply(&Scenario::builtin()).unwrap().planner.replan_s, 3.0);
    }
}

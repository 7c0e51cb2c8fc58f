//! The labeled datasets of `data/` and their scoring (DESIGN.md §5, TPA), as
//! `coordfield parse-bench` reports them: [`parse_dataset`] reads a JSONL dataset
//! (`data/README.md` gives its format), [`score`] judges one parse against its label, and
//! [`bench`] scores a parser over a dataset's lines.
//!
//! Like a scenario, a dataset is parsed from text: reading the file is the caller's job.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::{ParseError, ParsedTask};

/// Largest dataset read (bytes); the shipped one is about 115 KB.
pub const MAX_DATASET_BYTES: u64 = 64 << 20;

/// Longest `id` or `split` of a dataset line (characters): they are echoed in reports.
pub const MAX_LABEL_CHARS: usize = 200;

/// One labeled instruction.
#[derive(Debug, Clone, Deserialize)]
pub struct Labeled {
    pub id: String,
    pub split: String,
    pub text: String,
    pub expect: Expect,
}

/// What the parse must give.
#[derive(Debug, Clone, Deserialize)]
pub struct Expect {
    #[serde(default)]
    pub tasks: Vec<ExpectTask>,
    #[serde(default)]
    pub reject: bool,
}

/// One expected task.
#[derive(Debug, Clone, Deserialize)]
pub struct ExpectTask {
    #[serde(rename = "type")]
    pub kind: String,
    pub target: String,
    pub x: f64,
    pub y: f64,
    pub weight: f64,
}

/// Why a dataset cannot be scored; every variant names the file (and the line).
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A line that is not a labeled instruction.
    #[error("dataset {} line {line}: {source}", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        #[source]
        source: serde_json::Error,
    },
    /// An `id` or `split` longer than [`MAX_LABEL_CHARS`].
    #[error("dataset {} line {line}: `{field}` is longer than the limit of {MAX_LABEL_CHARS} characters", path.display())]
    LabelTooLong { path: PathBuf, line: usize, field: &'static str },
    /// No labeled instruction at all.
    #[error("dataset {} has no labeled instruction", path.display())]
    Empty { path: PathBuf },
}

/// The labeled instructions of `text`, the contents of the dataset file `path` (named in the
/// errors); blank lines are skipped.
pub fn parse_dataset(text: &str, path: &Path) -> Result<Vec<Labeled>, DatasetError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let l: Labeled = serde_json::from_str(line).map_err(|source| DatasetError::Json {
            path: path.to_path_buf(),
            line: i + 1,
            source,
        })?;
        for (field, v) in [("id", &l.id), ("split", &l.split)] {
            if v.chars().count() > MAX_LABEL_CHARS {
                return Err(DatasetError::LabelTooLong { path: path.to_path_buf(), line: i + 1, field });
            }
        }
        out.push(l);
    }
    if out.is_empty() {
        return Err(DatasetError::Empty { path: path.to_path_buf() });
    }
    Ok(out)
}

/// Per-field verdict of one instruction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Verdict {
    pub whole: bool,
    pub kind: bool,
    pub target: bool,
    pub location: bool,
    pub weight: bool,
}

/// Score one parse against its label (DESIGN.md §5): the whole parse is right when the task
/// count matches and, under the best pairing, every task has the right type and target, its
/// location within 25 m and the right priority level. A wrong count or a wrong rejection is
/// wrong on every field.
pub fn score(expect: &Expect, got: &Result<Vec<ParsedTask>, ParseError>) -> Verdict {
    let all = |b: bool| Verdict { whole: b, kind: b, target: b, location: b, weight: b };
    match got {
        Err(_) => all(expect.reject),
        Ok(tasks) => {
            if expect.reject || tasks.len() != expect.tasks.len() {
                return all(false);
            }
            // Best pairing: the permutation with the most fully right tasks (n is small;
            // beyond 7 tasks keep the written order).
            let n = tasks.len();
            let field = |e: &ExpectTask, t: &ParsedTask| {
                let k = e.kind == t.kind.name();
                let g = e.target == t.target.name();
                let l = (e.x - t.x).hypot(e.y - t.y) <= 25.0;
                let w = (e.weight - t.weight).abs() < 1e-6;
                [k, g, l, w]
            };
            let mut best: Option<(usize, [bool; 4])> = None;
            let mut perm: Vec<usize> = (0..n).collect();
            let mut consider = |perm: &[usize]| {
                let mut fields = [true; 4];
                let mut right = 0;
                for (i, &j) in perm.iter().enumerate() {
                    let f = field(&expect.tasks[i], &tasks[j]);
                    for (a, b) in fields.iter_mut().zip(f) {
                        *a &= b;
                    }
                    right += usize::from(f.iter().all(|x| *x));
                }
                if best.is_none_or(|(r, _)| right > r) {
                    best = Some((right, fields));
                }
            };
            if n <= 7 {
                permutations(&mut perm, 0, &mut consider);
            } else {
                consider(&perm);
            }
            let (right, f) = best.unwrap_or((0, [false; 4]));
            Verdict { whole: right == n, kind: f[0], target: f[1], location: f[2], weight: f[3] }
        }
    }
}

fn permutations(v: &mut Vec<usize>, k: usize, f: &mut impl FnMut(&[usize])) {
    if k == v.len() {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permutations(v, k + 1, f);
        v.swap(k, i);
    }
}

/// What one parse gave, with the LLM's reply statistics where there is one.
#[derive(Debug)]
pub struct Parsed {
    pub result: Result<Vec<ParsedTask>, ParseError>,
    /// `Some(valid JSON?)` for LLM backends, `None` for the embedded parser.
    pub valid_json: Option<bool>,
}

/// The `parse-bench` figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchFigures {
    pub instructions: usize,
    pub tpa: f64,
    pub type_accuracy: f64,
    pub target_accuracy: f64,
    pub location_accuracy: f64,
    pub weight_accuracy: f64,
    pub valid_json_rate: Option<f64>,
    pub latency_p50_ms: f64,
    pub latency_p95_ms: f64,
    pub rejections: usize,
    pub rejections_right: usize,
}

/// Score `parse` (one instruction's text to its [`Parsed`]) on `lines`, timing each parse;
/// before each line `stop` may end the scoring early (the caller then reports the interrupt,
/// not these partial figures). `on_wrong` sees every instruction scored wrong.
pub fn bench(
    lines: &[Labeled],
    mut parse: impl FnMut(&str) -> Parsed,
    mut stop: impl FnMut() -> bool,
    mut on_wrong: impl FnMut(&Labeled, &Parsed),
) -> BenchFigures {
    let mut sums = [0usize; 5];
    let mut latencies = Vec::with_capacity(lines.len());
    let mut json_ok = (0usize, 0usize);
    let (mut rejections, mut rejections_right) = (0, 0);
    for l in lines {
        if stop() {
            break;
        }
        let t0 = Instant::now();
        let parsed = parse(&l.text);
        latencies.push(t0.elapsed().as_secs_f64() * 1e3);
        if let Some(v) = parsed.valid_json {
            json_ok.0 += usize::from(v);
            json_ok.1 += 1;
        }
        let v = score(&l.expect, &parsed.result);
        if l.expect.reject {
            rejections += 1;
            rejections_right += usize::from(v.whole);
        }
        for (s, b) in sums.iter_mut().zip([v.whole, v.kind, v.target, v.location, v.weight]) {
            *s += usize::from(b);
        }
        if !v.whole {
            on_wrong(l, &parsed);
        }
    }
    let n = lines.len().max(1) as f64;
    latencies.sort_by(f64::total_cmp);
    BenchFigures {
        instructions: lines.len(),
        tpa: sums[0] as f64 / n,
        type_accuracy: sums[1] as f64 / n,
        target_accuracy: sums[2] as f64 / n,
        location_accuracy: sums[3] as f64 / n,
        weight_accuracy: sums[4] as f64 / n,
        valid_json_rate: (json_ok.1 > 0).then(|| json_ok.0 as f64 / json_ok.1 as f64),
        latency_p50_ms: nearest_rank(&latencies, 0.5),
        latency_p95_ms: nearest_rank(&latencies, 0.95),
        rejections,
        rejections_right,
    }
}

/// The `q` quantile of `sorted` by the nearest-rank rule (the value at rank ⌈q·n⌉, at least
/// the first); 0 for no values.
fn nearest_rank(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use citymap::scenario::{Target, TaskType};

    use super::*;

    fn task(kind: TaskType, target: Target, x: f64, y: f64, weight: f64) -> ParsedTask {
        ParsedTask { kind, target, x, y, radius: 50.0, weight, service: None }
    }

    fn expect(text: &str) -> Expect {
        serde_json::from_str(text).unwrap()
    }

    #[test]
    fn two_tasks_in_the_other_order_within_25_m_are_a_whole_right_parse() {
        let want = expect(
            r#"{"tasks": [{"type": "inspection", "target": "crowd", "x": 100, "y": 100, "weight": 0.75},
                          {"type": "tracking", "target": "vehicle", "x": 500, "y": 500, "weight": 0.75}]}"#,
        );
        let got = Ok(vec![
            task(TaskType::Tracking, Target::Vehicle, 510.0, 490.0, 0.75),
            task(TaskType::Inspection, Target::Crowd, 100.0, 120.0, 0.75),
        ]);
        let sut = score(&want, &got);
        assert_eq!(sut, Verdict { whole: true, kind: true, target: true, location: true, weight: true });
    }

    #[test]
    fn a_wrong_weight_fails_the_whole_parse_and_only_the_weight_field() {
        let want = expect(r#"{"tasks": [{"type": "patrol", "target": "area", "x": 0, "y": 0, "weight": 1.0}]}"#);
        let sut = score(&want, &Ok(vec![task(TaskType::Patrol, Target::Area, 0.0, 0.0, 0.5)]));
        assert_eq!(sut, Verdict { whole: false, kind: true, target: true, location: true, weight: false });
    }

    #[test]
    fn a_rejection_is_right_only_where_the_label_expects_one() {
        let reject = expect(r#"{"reject": true}"#);
        assert!(score(&reject, &Err(ParseError::NoTask)).whole);
        assert_eq!(score(&reject, &Ok(vec![task(TaskType::Patrol, Target::Area, 0.0, 0.0, 0.5)])), Verdict::default());
        assert_eq!(score(&expect(r#"{"tasks": []}"#), &Err(ParseError::NoTask)), Verdict::default());
    }

    #[test]
    fn a_bad_line_a_long_id_and_an_empty_file_are_errors_naming_the_file_and_the_line() {
        let path = Path::new("d.jsonl");
        let good = r#"{"id": "a", "split": "dev", "text": "patrol", "expect": {"reject": true}}"#;
        let sut = parse_dataset(&format!("{good}\n\nnot json\n"), path).unwrap_err().to_string();
        assert!(sut.starts_with("dataset d.jsonl line 3: "), "{sut}");
        let long = good.replace(r#""a""#, &format!("{:?}", "i".repeat(MAX_LABEL_CHARS + 1)));
        let sut = parse_dataset(&long, path).unwrap_err().to_string();
        assert_eq!(sut, "dataset d.jsonl line 1: `id` is longer than the limit of 200 characters");
        assert_eq!(parse_dataset("\n \n", path).unwrap_err().to_string(), "dataset d.jsonl has no labeled instruction");
        assert_eq!(parse_dataset(good, path).unwrap().len(), 1);
    }

    #[test]
    fn the_nearest_rank_quantile_takes_the_value_at_the_rounded_up_rank() {
        assert_eq!(nearest_rank(&[], 0.5), 0.0);
        assert_eq!(nearest_rank(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.0);
        assert_eq!(nearest_rank(&[1.0, 2.0, 3.0, 4.0], 0.95), 4.0);
        assert_eq!(nearest_rank(&[7.0], 0.0), 7.0);
    }
}

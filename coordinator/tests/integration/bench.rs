//! `coordfield bench` end to end: the real binary on a tiny scenario.

#![allow(clippy::unwrap_used)] // tests may panic on purpose

use std::path::Path;
use std::process::Output;

use coordinator::report::METRICS;
use serde_json::Value;
use test_support::fresh_dir;

use crate::coordfield;

const ALGORITHMS: [&str; 2] = ["coordfield", "hungarian"];

/// Every metric the bench summarises, as the report defines them.
fn metric_keys() -> impl Iterator<Item = &'static str> {
    METRICS.iter().map(|m| m.key)
}

/// The metrics that measure the machine (compute and wall time), not the allocation.
fn timing_keys() -> impl Iterator<Item = &'static str> {
    METRICS.iter().filter(|m| m.is_timing()).map(|m| m.key)
}

/// The tiny bench of the brief, into `out`.
fn tiny_bench(out: &Path) -> Output {
    tiny_bench_with(out, &[])
}

/// The tiny bench with `extra` options, into `out`.
fn tiny_bench_with(out: &Path, extra: &[&str]) -> Output {
    coordfield()
        .args([
            "bench",
            "--rounds",
            "2",
            "--algorithms",
            "coordfield,hungarian",
            "--uavs",
            "6",
            "--duration",
            "40",
            "--json",
        ])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .expect("spawn coordfield")
}

/// The bench's document, which must be on one line.
fn json_of(out: &Output) -> Value {
    let doc = test_support::json_of(out);
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim_end().lines().count(), 1, "stdout must be one line");
    doc
}

/// The document without the timing keys (top level and per metric).
fn without_timing(mut doc: Value) -> Value {
    let top = doc.as_object_mut().expect("object");
    top.remove("wall_time_s");
    // The command line as typed names each run's own output folder.
    let command = top.remove("command").expect("the document names the command that made it");
    assert!(command.as_str().is_some_and(|c| c.starts_with("coordfield bench")), "command: {command}");
    if let Some(Value::Object(algs)) = top.get_mut("algorithms") {
        for metrics in algs.values_mut() {
            let m = metrics.as_object_mut().expect("metrics object");
            for t in timing_keys() {
                assert!(m.remove(t).is_some(), "timing metric {t} is missing");
            }
        }
    }
    doc
}

#[test]
fn the_same_seeds_give_the_same_document_with_every_algorithm_and_metric() {
    let (d1, d2) = (fresh_dir("bench-a"), fresh_dir("bench-b"));
    let first = json_of(&tiny_bench(&d1));
    let second = json_of(&tiny_bench(&d2));

    assert_eq!(first["rounds"], 2);
    let algs = first["algorithms"].as_object().expect("algorithms object");
    assert_eq!(algs.len(), ALGORITHMS.len(), "{algs:?}");
    for a in ALGORITHMS {
        let metrics = algs.get(a).and_then(Value::as_object).unwrap_or_else(|| panic!("algorithm {a} missing"));
        for m in metric_keys() {
            let s = metrics.get(m).and_then(Value::as_object).unwrap_or_else(|| panic!("{a}: metric {m} missing"));
            if m == "distance_per_completed_task_m" && s["mean"].is_null() {
                // No round completed a task: no value, the same in both documents (below).
                assert!(s.values().all(Value::is_null), "{a}.{m}: {s:?}");
                continue;
            }
            for k in ["mean", "ci95", "min", "max"] {
                let v =
                    s.get(k).and_then(Value::as_f64).unwrap_or_else(|| panic!("{a}.{m}.{k} is not a number: {s:?}"));
                assert!(v.is_finite(), "{a}.{m}.{k} = {v}");
            }
            let (mean, ci, min, max) = (
                s["mean"].as_f64().unwrap(),
                s["ci95"].as_f64().unwrap(),
                s["min"].as_f64().unwrap(),
                s["max"].as_f64().unwrap(),
            );
            assert!(min <= mean + 1e-12 && mean <= max + 1e-12 && ci >= 0.0, "{a}.{m}: {s:?}");
        }
        assert_eq!(metrics["building_incursions"]["max"], 0.0, "{a} entered a building");
    }
    assert_eq!(without_timing(first), without_timing(second), "identical seeds must give identical results");

    // The other outputs: the document, one CSV row per algorithm × round, one per algorithm × metric.
    let saved: Value =
        serde_json::from_str(&std::fs::read_to_string(d1.join("bench.json")).expect("bench.json")).expect("JSON");
    assert_eq!(saved["rounds"], 2);
    let rounds = std::fs::read_to_string(d1.join("rounds.csv")).expect("rounds.csv");
    assert_eq!(rounds.lines().count(), 1 + 2 * ALGORITHMS.len(), "{rounds}");
    let header = rounds.lines().next().unwrap_or_default();
    for m in metric_keys() {
        assert!(header.split(',').any(|h| h == m), "rounds.csv lacks {m}: {header}");
    }
    let summary = std::fs::read_to_string(d1.join("summary.csv")).expect("summary.csv");
    assert_eq!(summary.lines().count(), 1 + METRICS.len() * ALGORITHMS.len());

    check_chart(&d1.join("bench.png"));
    let _ = std::fs::remove_dir_all(&d1);
    let _ = std::fs::remove_dir_all(&d2);
}

/// The chart is a real 1200×700 PNG with a drawing on it: bars in several colours, text.
fn check_chart(path: &Path) {
    let bytes = std::fs::read(path).expect("bench.png");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR");
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((w, h), (1200, 700));

    let mut decoder = png::Decoder::new(std::io::Cursor::new(&bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut buf).expect("PNG data");
    assert_eq!((frame.width, frame.height), (1200, 700));
    let channels = frame.color_type.samples();
    assert!(channels >= 3, "colour image expected, got {:?}", frame.color_type);
    let pixels: Vec<&[u8]> = buf[..frame.buffer_size()].chunks(channels).collect();
    let white = pixels.iter().filter(|p| p[..3] == [255, 255, 255]).count();
    let dark = pixels.iter().filter(|p| p[..3].iter().all(|c| *c < 80)).count();
    let coloured = pixels
        .iter()
        .filter(|p| {
            let (mx, mn) = (p[..3].iter().max().copied().unwrap_or(0), p[..3].iter().min().copied().unwrap_or(0));
            mx - mn > 60
        })
        .count();
    let distinct: std::collections::HashSet<[u8; 3]> = pixels.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let n = pixels.len();
    assert!(white > n / 2, "mostly white background expected: {white} of {n}");
    assert!(coloured > n / 100, "bars expected: only {coloured} coloured pixels of {n}");
    assert!(dark > 1000, "text and axes expected: only {dark} dark pixels");
    assert!(distinct.len() > 20, "anti-aliased text and several colours expected: {} colours", distinct.len());
}

#[test]
fn a_bad_algorithm_name_is_bad_input_that_names_it() {
    let out = coordfield()
        .args(["bench", "--rounds", "1", "--algorithms", "coordfield,warpdrive", "--json", "--out"])
        .arg(fresh_dir("bench-bad"))
        .output()
        .expect("spawn coordfield");
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("warpdrive"), "{err}");
    assert!(out.stdout.is_empty(), "nothing on stdout on bad input");
}

#[test]
fn zero_rounds_are_bad_input() {
    let out = coordfield().args(["bench", "--rounds", "0", "--json"]).output().expect("spawn");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rounds"));
}

#[test]
fn a_sweep_runs_every_fleet_size_and_arrival_scale_and_more_arrivals_release_more_tasks() {
    let out = fresh_dir("bench-sweep");
    let page = out.join("docs").join("SCALING.md");
    let run = coordfield()
        .args([
            "bench",
            "--sweep",
            "--sweep-uavs",
            "4,6",
            "--sweep-arrivals",
            "0,4",
            "--rounds",
            "2",
            "--algorithms",
            "coordfield,hungarian",
            "--duration",
            "120",
            "--json",
            "--out",
        ])
        .arg(&out)
        .arg("--markdown")
        .arg(&page)
        .output()
        .expect("spawn coordfield");
    let doc = json_of(&run);
    let cells = doc["cells"].as_array().unwrap();
    let grid: Vec<(u64, f64)> =
        cells.iter().map(|c| (c["uavs"].as_u64().unwrap(), c["arrival_scale"].as_f64().unwrap())).collect();
    assert_eq!(grid, [(4, 0.0), (4, 4.0), (6, 0.0), (6, 4.0)]);
    for c in cells {
        for a in ALGORITHMS {
            let cr = c["algorithms"][a]["completion_rate"]["mean"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&cr), "{a}: CR {cr}");
        }
    }
    let released = |i: usize| cells[i]["tasks_released_mean"].as_f64().unwrap();
    assert!(released(1) > released(0), "arrivals ×4 released {} tasks, ×0 {}", released(1), released(0));
    assert!(out.join("sweep.csv").is_file());
    let md = std::fs::read_to_string(&page).unwrap();
    assert!(md.contains("coordfield bench --sweep"), "the page names its command");
    assert!(md.contains("| 6 | ×4 |"), "a row per cell:\n{md}");
}

/// `coordfield ARGS`, which must fail as bad input (exit 2) with one line on stderr and
/// nothing on stdout; that line.
fn bad_input(args: &[&str]) -> String {
    let out = coordfield().args(args).output().expect("spawn coordfield");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: one line expected: {err}");
    assert!(out.stdout.is_empty(), "{args:?}: nothing on stdout on bad input");
    err
}

/// `rounds.csv` without its timing columns.
fn rows_without_timing(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("rounds.csv")).expect("rounds.csv");
    let rows: Vec<Vec<String>> = text.lines().map(|l| l.split(',').map(str::to_owned).collect()).collect();
    let timing: Vec<usize> =
        rows[0].iter().enumerate().filter(|(_, h)| timing_keys().any(|t| t == *h)).map(|(i, _)| i).collect();
    assert!(!timing.is_empty(), "rounds.csv has the timing columns");
    rows.into_iter()
        .map(|r| r.into_iter().enumerate().filter(|(i, _)| !timing.contains(i)).map(|(_, c)| c).collect())
        .collect()
}

/// The results page without what measures the machine or names the folders: the command
/// line, the machine line and the rows of the timing metrics.
fn page_without_timing(path: &Path) -> String {
    let timing_labels: Vec<String> =
        METRICS.iter().filter(|m| m.is_timing()).map(|m| format!("| {} |", m.label)).collect();
    std::fs::read_to_string(path)
        .expect("results page")
        .lines()
        .filter(|l| !l.starts_with("Generated by") && !l.starts_with("Machine:"))
        .filter(|l| !timing_labels.iter().any(|t| l.starts_with(t.as_str())))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn two_shards_merged_equal_one_run() {
    let root = fresh_dir("bench-shards");
    let (whole, one, two, merged) = (root.join("whole"), root.join("s1"), root.join("s2"), root.join("merged"));
    let whole_page = root.join("whole-page").join("RESULTS.md");
    let whole_run = tiny_bench_with(&whole, &["--markdown", whole_page.to_str().unwrap()]);
    let whole_doc = json_of(&whole_run);
    for (k, dir) in [("1/2", &one), ("2/2", &two)] {
        let manifest = json_of(&tiny_bench_with(dir, &["--shard", k]));
        assert_eq!(manifest["bench"]["shards"], 2, "{manifest}");
        assert!(!dir.join("bench.json").exists(), "a shard writes no bench.json of its own");
        // Contiguous blocks of the round-major queue: round 0 of both algorithms, then round 1.
        let rows = rows_without_timing(dir);
        let round = if k == "1/2" { "0" } else { "1" };
        assert_eq!(rows.len(), 1 + ALGORITHMS.len(), "{k}: {rows:?}");
        assert!(rows[1..].iter().all(|r| r[1] == round), "{k} runs round {round} only: {rows:?}");
    }
    let merged_page = root.join("merged-page").join("RESULTS.md");
    let merge = coordfield()
        .args(["bench", "--json", "--merge"])
        .args([&two, &one])
        .arg("--out")
        .arg(&merged)
        .arg("--markdown")
        .arg(&merged_page)
        .output()
        .expect("spawn coordfield");
    let merged_doc = json_of(&merge);

    assert_eq!(without_timing(merged_doc.clone()), without_timing(whole_doc.clone()), "every metric bit for bit");
    let saved: Value = serde_json::from_str(&std::fs::read_to_string(merged.join("bench.json")).unwrap()).unwrap();
    assert_eq!(saved, merged_doc, "bench.json is the document printed");
    assert_eq!(rows_without_timing(&merged), rows_without_timing(&whole), "rounds.csv, row for row");
    assert_eq!(
        std::fs::read_to_string(merged.join("scenario.toml")).unwrap(),
        std::fs::read_to_string(whole.join("scenario.toml")).unwrap()
    );
    let summary = std::fs::read_to_string(merged.join("summary.csv")).expect("summary.csv");
    assert_eq!(summary.lines().count(), 1 + METRICS.len() * ALGORITHMS.len());
    check_chart(&merged.join("bench.png"));
    assert_eq!(page_without_timing(&merged_page), page_without_timing(&whole_page), "the results page");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_shard_that_is_not_k_of_n_or_that_comes_with_merge_is_bad_input_on_one_line() {
    for wrong in ["0/2", "3/2", "a/b", "1/0", "2"] {
        let err = bad_input(&["bench", "--rounds", "1", "--shard", wrong, "--out", "/nonexistent/never"]);
        assert!(err.contains("--shard") && err.contains(wrong), "{wrong}: {err}");
    }
    let err = bad_input(&["bench", "--shard", "1/2", "--merge", "/nonexistent/a", "/nonexistent/b"]);
    assert!(err.contains("--shard") && err.contains("--merge"), "{err}");
    let err = bad_input(&["bench", "--merge", "/nonexistent/a", "--rounds", "3"]);
    assert!(err.contains("--rounds"), "a merge runs nothing, so it takes no bench options: {err}");
    let err = bad_input(&["bench", "--rounds", "1", "--algorithms", "coordfield", "--shard", "2/3"]);
    assert!(err.contains("--shard 2/3") && err.contains("1 episodes"), "more shards than episodes: {err}");
}

#[test]
fn a_merge_of_a_folder_that_is_no_shard_of_shards_of_two_benches_or_of_too_few_shards_names_them() {
    let root = fresh_dir("bench-merge-bad");
    let shard = |name: &str, k: &str, seed_base: &str| {
        let dir = root.join(name);
        let args = ["bench", "--rounds", "1", "--algorithms", "coordfield,hungarian", "--uavs", "4"];
        let run = coordfield()
            .args(args)
            .args(["--duration", "20", "--seed-base", seed_base, "--shard", k, "--json", "--out"])
            .arg(&dir)
            .output()
            .expect("spawn coordfield");
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        dir.to_str().unwrap().to_owned()
    };
    let (a1, a2, b2) = (shard("a1", "1/2", "1"), shard("a2", "2/2", "1"), shard("b2", "2/2", "9"));
    let plain = root.join("plain");
    std::fs::create_dir_all(&plain).unwrap();
    let plain = plain.to_str().unwrap();
    let out = root.join("merged");
    let out = out.to_str().unwrap();
    let merge = |dirs: &[&str]| {
        let mut args = vec!["bench", "--merge"];
        args.extend_from_slice(dirs);
        args.extend_from_slice(&["--out", out, "--json"]);
        bad_input(&args)
    };

    let err = merge(&[&a1, plain]);
    assert!(err.contains(plain) && err.contains("not a shard output"), "{err}");
    let err = merge(&[&a1, &b2]);
    assert!(err.contains(&b2) && err.contains("another bench") && err.contains("seed_base 1 vs 9"), "{err}");
    let err = merge(&[&a1]);
    assert!(err.contains("shard 2/2 is missing"), "{err}");
    let err = merge(&[&a1, &a2, &a2]);
    assert!(err.contains("shard 2/2 is given twice") && err.contains(&a2), "{err}");
    // A shard whose rows were cut short is not its share.
    let rows = std::path::Path::new(&a2).join("rounds.csv");
    let text = std::fs::read_to_string(&rows).unwrap();
    std::fs::write(&rows, text.lines().next().unwrap().to_owned() + "\n").unwrap();
    let err = merge(&[&a1, &a2]);
    assert!(err.contains(&a2) && err.contains("shard 2/2"), "{err}");
    let err = bad_input(&["bench", "--merge", &a1, &a2, "--out", &a1]);
    assert!(err.contains("--out") && err.contains(&a1), "{err}");
    assert!(!std::path::Path::new(out).join("bench.json").exists(), "nothing merged from bad shards");
    let _ = std::fs::remove_dir_all(&root);
}

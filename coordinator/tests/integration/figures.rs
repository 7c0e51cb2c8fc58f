//! What a run leaves to look at: the three figures (PNG and SVG), the trace, and the replay
//! page, in both modes; the page works in a headless Chromium.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use test_support::fresh_dir;

use crate::coordfield;

const FIGURES: [&str; 3] = ["map", "phi", "trajectories"];
const FIGURE_SIZE: (u32, u32) = (1240, 1000);

/// A short run of the built-in scenario into a fresh folder.
fn run(mode: &str, name: &str) -> PathBuf {
    let out = fresh_dir(&format!("figures-{name}"));
    let res = coordfield()
        .args(["run", "--mode", mode, "--uavs", "6", "--duration", "40", "--seed", "2", "--json", "--out"])
        .arg(&out)
        .output()
        .expect("spawn coordfield");
    assert!(res.status.success(), "coordfield run failed: {}", String::from_utf8_lossy(&res.stderr));
    out
}

/// One inproc run shared by the tests of this file.
fn inproc_run() -> &'static Path {
    static OUT: OnceLock<PathBuf> = OnceLock::new();
    OUT.get_or_init(|| run("inproc", "inproc"))
}

/// Decoded RGB pixels of a PNG, after checking its size.
fn pixels(path: &Path, size: (u32, u32)) -> Vec<[u8; 3]> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut decoder = png::Decoder::new(std::io::Cursor::new(&bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut buf).expect("PNG data");
    assert_eq!((frame.width, frame.height), size, "{}", path.display());
    let channels = frame.color_type.samples();
    assert!(channels >= 3, "{}: colour image expected, got {:?}", path.display(), frame.color_type);
    buf[..frame.buffer_size()].chunks(channels).map(|p| [p[0], p[1], p[2]]).collect()
}

/// A figure with a drawing on it: many colours, most of it not the white background, some
/// strongly coloured marks and dark text.
fn assert_not_blank(path: &Path) {
    let px = pixels(path, FIGURE_SIZE);
    let n = px.len();
    let background = px.iter().filter(|p| **p == [255, 255, 255]).count();
    let coloured =
        px.iter().filter(|p| p.iter().max().copied().unwrap_or(0) - p.iter().min().copied().unwrap_or(0) > 60).count();
    let dark = px.iter().filter(|p| p.iter().all(|c| *c < 80)).count();
    let distinct: std::collections::HashSet<[u8; 3]> = px.iter().copied().collect();
    let name = path.display();
    assert!(n - background > n / 3, "{name}: only {} of {n} pixels are not background", n - background);
    assert!(coloured > n / 200, "{name}: only {coloured} strongly coloured pixels");
    assert!(dark > 2000, "{name}: only {dark} dark pixels (text, axes)");
    assert!(distinct.len() > 50, "{name}: only {} distinct colours", distinct.len());
}

fn assert_run_outputs(out: &Path) {
    for stem in FIGURES {
        assert_not_blank(&out.join(format!("{stem}.png")));
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).expect("svg");
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{stem}.svg is a whole SVG");
        assert!(svg.contains("x (m, east)") && svg.contains("seed 2"), "{stem}.svg has axis labels and the title");
    }
    let trace = world::shell::read_trace(&out.join("trace.cftrace")).expect("the trace decodes");
    assert_eq!(trace.header.uav_kinds.len(), 6);
    assert_eq!(trace.header.seed, 2);
    assert_eq!(trace.ticks.len(), 401, "every tick of 40 s and the final state");
    let page = std::fs::read_to_string(out.join("replay.html")).expect("replay.html");
    assert!(page.contains("\"meta\"") && !page.contains("/*__DATA__*/"), "the data is embedded");
}

#[test]
fn an_inproc_run_leaves_three_figures_the_trace_and_the_replay_page() {
    assert_run_outputs(inproc_run());
}

#[test]
fn a_process_run_leaves_the_same_outputs_built_from_the_world_process_trace() {
    let out = run("process", "process");
    assert_run_outputs(&out);
    // Same seed, same record: the trace of the world process equals the inproc one.
    let a = world::shell::read_trace(&out.join("trace.cftrace")).expect("process trace");
    let b = world::shell::read_trace(&inproc_run().join("trace.cftrace")).expect("inproc trace");
    assert_eq!(a.ticks, b.ticks, "both modes record the same episode");
    assert_eq!(a.scenes, b.scenes);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn replay_of_a_damaged_trace_is_bad_input_that_says_what_is_wrong() {
    let good = std::fs::read(inproc_run().join("trace.cftrace")).expect("trace");
    let dir = fresh_dir("figures-damaged");
    std::fs::create_dir_all(&dir).expect("dir");
    let mut future = good.clone();
    future[8] = future[8].wrapping_add(1);
    let cases: [(&str, Vec<u8>, &str); 3] = [
        ("truncated.cftrace", good[..good.len() / 2].to_vec(), "truncated trace"),
        ("future.cftrace", future, "format version"),
        ("notes.txt", b"hello".to_vec(), "not a CoordField trace"),
    ];
    for (name, bytes, expect) in cases {
        let path = dir.join(name);
        std::fs::write(&path, bytes).expect("write");
        let res = coordfield().arg("replay").arg(&path).output().expect("spawn");
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(expect) && err.contains(name), "{name}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn replay_writes_a_self_contained_page_from_a_trace() {
    let dir = fresh_dir("figures-replay-cmd");
    std::fs::create_dir_all(&dir).expect("dir");
    let page = dir.join("page.html");
    let res = coordfield()
        .arg("replay")
        .arg(inproc_run().join("trace.cftrace"))
        .arg("--out")
        .arg(&page)
        .output()
        .expect("spawn");
    assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
    let html = std::fs::read_to_string(&page).expect("page");
    for external in ["src=\"http", "href=\"http", "<link", "src=\"//", "import("] {
        assert!(!html.contains(external), "the page must load nothing: found {external}");
    }
    assert!(html.contains("<canvas"), "a canvas to draw on");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Debian's `chromium` (or `COORDFIELD_CHROMIUM`), if installed.
fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("COORDFIELD_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).flat_map(|d| ["chromium", "chromium-browser"].map(|n| d.join(n))).find(|p| p.is_file())
}

#[test]
fn the_replay_page_loads_in_headless_chromium_draws_and_moves_when_played() {
    let Some(browser) = chromium() else {
        if std::env::var_os("COORDFIELD_REQUIRE_CHROMIUM").is_some() {
            panic!("COORDFIELD_REQUIRE_CHROMIUM is set but no chromium was found on PATH");
        }
        eprintln!(
            "SKIPPED the_replay_page_loads_in_headless_chromium: no `chromium` on PATH \
             (apt-get install -y chromium; set COORDFIELD_REQUIRE_CHROMIUM=1 to make this a failure)"
        );
        return;
    };
    let page = inproc_run().join("replay.html");
    let profile = fresh_dir("figures-chromium-profile");
    let url = format!("file://{}#selftest", page.canonicalize().expect("page path").display());
    let mut child = Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--window-size=1400,1000",
            "--virtual-time-budget=30000",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(&url)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn chromium");
    let (stdout, stderr) = (child.stdout.take().expect("stdout"), child.stderr.take().expect("stderr"));
    let out_thread = std::thread::spawn(move || std::io::read_to_string(stdout).unwrap_or_default());
    let err_thread = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default());
    let started = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if started.elapsed() > Duration::from_secs(180) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium did not finish in 180 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let dom = out_thread.join().unwrap_or_default();
    let log = err_thread.join().unwrap_or_default();
    let _ = std::fs::remove_dir_all(&profile);

    // Chromium logs every console message (any level, uncaught errors, CSP violations) as a
    // CONSOLE line; the page itself logs nothing, so any such line is a failure.
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(console.is_empty(), "console output from the page: {console:#?}");
    let start = dom.find("<pre id=\"selftest\">").unwrap_or_else(|| panic!("no self-test result in the page:\n{log}"));
    let body = &dom[start + "<pre id=\"selftest\">".len()..];
    let body = body[..body.find("</pre>").expect("end of result")]
        .replace("&amp;", "&")
        .replace("&lt;", "<")
        .replace("&gt;", ">");
    let r: serde_json::Value = serde_json::from_str(&body).expect("self-test JSON");
    let num = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {r}"));
    assert_eq!(r["errors"].as_array().map(Vec::len), Some(0), "errors in the page: {r}");
    assert!(num("width") >= 200.0 && num("height") >= 200.0, "{r}");
    assert!(num("foreground_before") > 0.3 * num("samples"), "the canvas is mostly blank: {r}");
    assert!(num("colours_before") > 20.0, "too few colours on the canvas: {r}");
    assert!(num("t_after") > num("t_before"), "play did not advance the time: {r}");
    assert!(num("changed_samples") > 0.001 * num("samples"), "the picture did not change after play: {r}");
}

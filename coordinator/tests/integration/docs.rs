//! The documentation holds together: every relative link in README.md, ARCHITECTURE.md,
//! CHANGELOG.md and every `.md` file under `docs/` points at a file that exists inside the
//! repository, every `#fragment` names a heading of its target, and the README and
//! ARCHITECTURE stay within their size limits.
//!
//! Links are `[text](target)` and `![alt](target)`; `http(s)://` and `mailto:` targets are
//! not followed. Headings become anchors by GitHub's rule: lowercase, spaces to `-`, every
//! character other than a letter, a digit, `-` or `_` dropped, and `-1`, `-2`, … appended to
//! repeats. Fenced code blocks and inline code are not Markdown, so links and headings there
//! do not count.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use test_support::{files_under, workspace_root};

/// Largest README.md, in bytes.
const README_MAX_BYTES: u64 = 12_288;
/// Largest ARCHITECTURE.md, in bytes.
const ARCHITECTURE_MAX_BYTES: u64 = 25_600;

/// The Markdown files the link check covers, sorted.
fn doc_files(root: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> =
        ["README.md", "ARCHITECTURE.md", "CHANGELOG.md"].iter().map(|f| root.join(f)).collect();
    files.extend(files_under(&root.join("docs"), "md"));
    files.sort();
    files
}

/// The lines of `text` that are Markdown: fenced code blocks (``` or ~~~) are blanked, so
/// line numbers stay right.
fn prose_lines(text: &str) -> Vec<&str> {
    let mut fence: Option<&str> = None;
    text.lines()
        .map(|line| {
            let trimmed = line.trim_start();
            match fence {
                Some(f) => {
                    if trimmed.starts_with(f) {
                        fence = None;
                    }
                    ""
                }
                None if trimmed.starts_with("```") || trimmed.starts_with("~~~") => {
                    fence = Some(&trimmed[..3]);
                    ""
                }
                None => line,
            }
        })
        .collect()
}

/// `line` with its inline code spans (a run of backticks up to the next run of the same
/// length) removed.
fn without_code_spans(line: &str) -> String {
    let mut out = String::new();
    let mut rest = line;
    while let Some(start) = rest.find('`') {
        out.push_str(&rest[..start]);
        let ticks = rest[start..].len() - rest[start..].trim_start_matches('`').len();
        let after = &rest[start + ticks..];
        let fence = &rest[start..start + ticks];
        match after.find(fence) {
            Some(end) => rest = &after[end + ticks..],
            None => {
                // An unmatched backtick is a literal backtick.
                out.push_str(fence);
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// The targets of the inline links and images on one line of prose.
fn link_targets(line: &str) -> Vec<String> {
    let line = without_code_spans(line);
    let mut targets = Vec::new();
    let mut rest = line.as_str();
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        // The target runs to the `)` that balances the `(`.
        let mut depth = 0usize;
        let mut end = None;
        for (j, c) in after.char_indices() {
            match c {
                '(' => depth += 1,
                ')' if depth == 0 => {
                    end = Some(j);
                    break;
                }
                ')' => depth -= 1,
                _ => {}
            }
        }
        let Some(end) = end else { break };
        let inner = after[..end].trim();
        // `(<target> "title")` or `(target "title")`: the target is the first word.
        let target = match inner.strip_prefix('<') {
            Some(t) => t.split('>').next().unwrap_or_default(),
            None => inner.split_whitespace().next().unwrap_or_default(),
        };
        targets.push(target.to_owned());
        rest = &after[end..];
    }
    targets
}

/// GitHub's anchor for a heading's text (code spans keep their text: `` `coordfield run` ``
/// becomes `coordfield-run`).
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            '-' | '_' => Some(c),
            c if c.is_alphanumeric() => Some(c),
            _ => None,
        })
        .collect()
}

/// Every anchor the headings of `text` define, repeats numbered as GitHub numbers them.
fn anchors(text: &str) -> Vec<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = Vec::new();
    for line in prose_lines(text) {
        let hashes = line.len() - line.trim_start_matches('#').len();
        if !(1..=6).contains(&hashes) || !line[hashes..].starts_with(' ') {
            continue;
        }
        let title = line[hashes..].trim().trim_end_matches('#');
        let base = slug(title);
        let n = seen.entry(base.clone()).or_insert(0);
        out.push(if *n == 0 { base.clone() } else { format!("{base}-{n}") });
        *n += 1;
    }
    out
}

/// One link that does not resolve, and why.
#[derive(Debug, PartialEq)]
struct Broken {
    file: PathBuf,
    line: usize,
    target: String,
    why: String,
}

/// Check every relative link of the Markdown file `file` (contents `text`) against the
/// files under `root`. `anchors_of` gives the anchors of another Markdown file.
fn check_file(
    root: &Path,
    file: &Path,
    text: &str,
    anchors_of: &mut dyn FnMut(&Path) -> Option<Vec<String>>,
) -> (usize, Vec<Broken>) {
    let own = anchors(text);
    let mut checked = 0;
    let mut broken = Vec::new();
    let dir = file.parent().expect("a file has a folder");
    for (i, line) in prose_lines(text).iter().enumerate() {
        for target in link_targets(line) {
            if target.starts_with("http://") || target.starts_with("https://") || target.starts_with("mailto:") {
                continue;
            }
            checked += 1;
            let mut report = |why: String| {
                broken.push(Broken { file: file.to_path_buf(), line: i + 1, target: target.clone(), why })
            };
            let (path, fragment) = match target.split_once('#') {
                Some((p, f)) => (p, Some(f)),
                None => (target.as_str(), None),
            };
            if path.is_empty() {
                match fragment {
                    Some(f) if own.iter().any(|a| a == f) => {}
                    Some(f) => report(format!("no heading with the anchor #{f} in this file")),
                    None => report("an empty link".into()),
                }
                continue;
            }
            let resolved = dir.join(path);
            let Ok(canonical) = resolved.canonicalize() else {
                report(format!("{} does not exist", resolved.display()));
                continue;
            };
            if !canonical.starts_with(root) {
                report(format!("{} is outside the repository", canonical.display()));
                continue;
            }
            let Some(f) = fragment else { continue };
            if canonical.extension().is_some_and(|x| x == "md") {
                match anchors_of(&canonical) {
                    Some(list) if list.iter().any(|a| a == f) => {}
                    Some(_) => report(format!("no heading with the anchor #{f} in {}", canonical.display())),
                    None => report(format!("cannot read {}", canonical.display())),
                }
            }
        }
    }
    (checked, broken)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

#[test]
fn every_relative_link_in_the_docs_resolves() {
    let root = workspace_root().canonicalize().expect("repository root");
    let files = doc_files(&root);
    let mut cache: BTreeMap<PathBuf, Option<Vec<String>>> = BTreeMap::new();
    let mut anchors_of = |p: &Path| {
        cache.entry(p.to_path_buf()).or_insert_with(|| std::fs::read_to_string(p).ok().map(|t| anchors(&t))).clone()
    };
    let mut checked = 0;
    let mut broken = Vec::new();
    for file in &files {
        let (n, b) = check_file(&root, file, &read(file), &mut anchors_of);
        checked += n;
        broken.extend(b);
    }
    let report: Vec<String> = broken
        .iter()
        .map(|b| {
            let file = b.file.strip_prefix(&root).unwrap_or(&b.file);
            format!("{}:{}: ({}) {}", file.display(), b.line, b.target, b.why)
        })
        .collect();
    assert!(report.is_empty(), "{} of {checked} relative links do not resolve:\n{}", report.len(), report.join("\n"));
    // A parser that found nothing would pass vacuously: the docs hold far more links than this.
    assert!(checked >= 100, "only {checked} relative links found in {} files: is the link parser broken?", files.len());
}

#[test]
fn the_readme_is_at_most_12_kib() {
    let sut = workspace_root().join("README.md");
    let len = std::fs::metadata(&sut).expect("README.md").len();
    assert!(len <= README_MAX_BYTES, "README.md is {len} bytes, more than {README_MAX_BYTES}: move detail into docs/");
}

#[test]
fn the_architecture_document_is_at_most_25_kib() {
    let sut = workspace_root().join("ARCHITECTURE.md");
    let len = std::fs::metadata(&sut).expect("ARCHITECTURE.md").len();
    assert!(len <= ARCHITECTURE_MAX_BYTES, "ARCHITECTURE.md is {len} bytes, more than {ARCHITECTURE_MAX_BYTES}");
}

#[test]
fn headings_become_github_anchors() {
    let sut = anchors(
        "# The tick, in lockstep mode (the default)\n## `coordfield run`\n### 2026-12-14 — protocol 4\n\
         ## Notes\n## Notes\n```\n# not a heading\n```\n#no-space\n### φ and σ_j: 30% less\n",
    );
    assert_eq!(
        sut,
        [
            "the-tick-in-lockstep-mode-the-default",
            "coordfield-run",
            "2026-12-14--protocol-4",
            "notes",
            "notes-1",
            "φ-and-σ_j-30-less",
        ]
    );
}

#[test]
fn links_in_code_are_not_links_and_titles_are_not_targets() {
    assert_eq!(link_targets("see [a](x.md) and ![b](img/c.png \"title\")"), ["x.md", "img/c.png"]);
    assert_eq!(link_targets("`[a](not-a-link)` but [b](<d e.md>) and [f](g_(h).md#i)"), ["d e.md", "g_(h).md#i"]);
    assert!(link_targets("``code with ` and [a](b)`` only").is_empty());
}

#[test]
fn a_missing_file_a_missing_anchor_and_a_link_out_of_the_repo_are_each_reported() {
    let base = test_support::fresh_dir("docs-check");
    std::fs::create_dir_all(base.join("repo/docs")).expect("temp dir");
    let base = base.canonicalize().expect("temp dir");
    let root = base.join("repo");
    std::fs::write(root.join("docs/other.md"), "# Other page\n## Its section\n").expect("write");
    std::fs::write(base.join("outside.md"), "# Outside\n").expect("write");
    let text = "# Top\n[ok](docs/other.md#its-section) [ok](#top) [web](https://example.com/x)\n\
                [gone](docs/missing.md)\n[bad anchor](docs/other.md#no-such-section)\n\
                [bad own anchor](#nowhere)\n[outside](../outside.md)\n\
                ```\n[in a fence](docs/also-missing.md)\n```\n";
    let mut anchors_of = |p: &Path| std::fs::read_to_string(p).ok().map(|t| anchors(&t));
    let (checked, sut) = check_file(&root, &root.join("README.md"), text, &mut anchors_of);
    let _ = std::fs::remove_dir_all(&base);
    assert_eq!(checked, 6);
    let found: Vec<(usize, &str, &str)> =
        sut.iter().map(|b| (b.line, b.target.as_str(), b.why.split(' ').next_back().unwrap_or_default())).collect();
    assert_eq!(
        found,
        [
            (3, "docs/missing.md", "exist"),
            (4, "docs/other.md#no-such-section", &*root.join("docs/other.md").display().to_string()),
            (5, "#nowhere", "file"),
            (6, "../outside.md", "repository"),
        ]
    );
}

/// The rows `| `section.key` | default | [lo, hi] |` of the allocators guide's tables.
fn allocator_key_rows(text: &str) -> Vec<(String, String, String, String)> {
    text.lines()
        .filter_map(|l| {
            let cells: Vec<&str> = l.trim().trim_matches('|').split('|').map(str::trim).collect();
            let [key, default, range] = cells.as_slice() else { return None };
            let key = key.strip_prefix('`')?.strip_suffix('`')?;
            let (section, name) = key.split_once('.')?;
            Some((section.to_owned(), name.to_owned(), (*default).to_owned(), (*range).to_owned()))
        })
        .collect()
}

#[test]
fn every_allocator_key_of_the_guide_has_the_scenarios_default_and_a_valid_range() {
    use citymap::scenario::Scenario;
    let rows = allocator_key_rows(&read(&workspace_root().join("docs/guide/allocators.md")));
    let builtin = Scenario::builtin();
    let doc = serde_json::to_value(&builtin).expect("scenario as JSON");
    let mut keys = std::collections::BTreeSet::new();
    for (section, name, default, range) in &rows {
        let key = format!("{section}.{name}");
        let value = &doc[section.as_str()][name.as_str()];
        let want: f64 = default.parse().unwrap_or_else(|_| panic!("{key}: default {default:?} is not a number"));
        assert_eq!(value.as_f64(), Some(want), "{key}: the guide says {default}, the built-in scenario {value}");
        let (lo, hi) = range
            .strip_prefix('[')
            .and_then(|r| r.strip_suffix(']'))
            .and_then(|r| r.split_once(", "))
            .unwrap_or_else(|| panic!("{key}: range {range:?} is not [lo, hi]"));
        let (lo, hi): (f64, f64) = (lo.parse().expect("lo"), hi.parse().expect("hi"));
        assert!(lo < hi && (lo..=hi).contains(&want), "{key}: default {want} outside [{lo}, {hi}]");
        for end in [lo, hi] {
            let mut tuned = doc.clone();
            tuned[section.as_str()][name.as_str()] =
                if value.is_u64() { serde_json::json!(end as u64) } else { serde_json::json!(end) };
            let sut: Scenario = serde_json::from_value(tuned).unwrap_or_else(|e| panic!("{key} = {end}: {e}"));
            sut.validate(None).unwrap_or_else(|e| panic!("{key} = {end} is in the guide's range but refused: {e}"));
        }
        keys.insert(key);
    }
    // The keys PARAMS-14 names for every algorithm are all in the guide.
    for k in ["planner.keep_s", "planner.aco_rho", "planner.woa_iterations", "cbba.bundle_len", "lloyd.point_sigma_m"] {
        assert!(keys.contains(k), "{k} has no row in docs/guide/allocators.md");
    }
    assert!(keys.len() >= 25, "only {} key rows found: is the table parser broken?", keys.len());
}

/// The folders the code map names (`dir/` at the start of a line of the fenced block under
/// `## Code map`), and the text of its `Dependencies:` paragraph.
fn code_map(architecture: &str) -> (Vec<String>, String) {
    let section = architecture.split("\n## Code map\n").nth(1).expect("a `## Code map` section");
    let block = section.split("```").nth(1).expect("a fenced block in the code map");
    let dirs = block.lines().filter_map(|l| l.split_whitespace().next()?.strip_suffix('/')).map(str::to_owned);
    let deps = section.split("\nDependencies:").nth(1).expect("a `Dependencies:` paragraph");
    (dirs.collect(), deps.split("\n\n").next().unwrap_or_default().to_owned())
}

#[test]
fn the_code_map_names_every_crate_of_the_workspace_and_its_dependency_line_every_library() {
    let root = workspace_root();
    let crates = crate::manifests::workspace_crates(&root);
    assert!(crates.iter().any(|(dir, _)| dir == "semantic"), "no semantic crate in the workspace: {crates:?}");
    let (sut, deps) = code_map(&read(&root.join("ARCHITECTURE.md")));
    for (dir, name) in &crates {
        assert!(sut.contains(dir), "ARCHITECTURE.md's code map has no line for the crate {dir}/: {sut:?}");
        if name != "test-support" {
            let named = deps.split(|c: char| !(c.is_alphanumeric() || c == '-')).any(|w| w == name);
            assert!(named, "ARCHITECTURE.md's dependency line does not name {name}: {deps:?}");
        }
    }
    for dir in &sut {
        let is_crate = root.join(dir).join("Cargo.toml").exists();
        assert!(!is_crate || crates.iter().any(|(d, _)| d == dir), "the code map names {dir}/, not a workspace member");
    }
}

//! The crate graph keeps `semantic` apart from the simulator: of the workspace's crates it
//! depends on `citymap` alone (ARCHITECTURE.md, code map).

use std::collections::BTreeSet;
use std::path::Path;

/// The package names of the `[section]` of a Cargo manifest (`name.workspace = true`,
/// `name = …`, `[section.name]`).
fn names_in(manifest: &str, section: &str) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    let mut inside = false;
    for line in manifest.lines().map(str::trim) {
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            inside = header == section;
            if let Some(name) = header.strip_prefix(section).and_then(|h| h.strip_prefix('.')) {
                names.insert(name.to_owned());
            }
            continue;
        }
        if inside && !line.is_empty() && !line.starts_with('#') {
            let key = line.split(['=', '.']).next().unwrap_or_default().trim();
            names.insert(key.trim_matches('"').to_owned());
        }
    }
    names
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

#[test]
fn semantic_depends_on_no_crate_of_the_workspace_but_citymap() {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    // The workspace's own crates: the `[workspace.dependencies]` given by a path.
    let ours: BTreeSet<String> = read(&here.join("../Cargo.toml"))
        .lines()
        .filter(|l| l.contains("path = "))
        .filter_map(|l| l.split('=').next().map(|n| n.trim().to_owned()))
        .collect();
    assert!(ours.contains("world") && ours.contains("citymap"), "workspace crates not found: {ours:?}");
    let manifest = read(&here.join("Cargo.toml"));
    let mut sut = BTreeSet::new();
    for section in ["dependencies", "dev-dependencies", "build-dependencies"] {
        sut.extend(names_in(&manifest, section).into_iter().filter(|n| ours.contains(n)));
    }
    assert_eq!(sut, BTreeSet::from(["citymap".to_owned()]), "semantic/Cargo.toml");
}

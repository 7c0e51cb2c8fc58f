//! The manifests keep one build for the binary and the tests. A dev-dependency that turns on
//! a feature of a crate the binary uses too (divan's default `wrap_help` did: clap's
//! `wrap_help`, then bitflags' `std`) makes `cargo test` after `cargo build` compile that
//! crate and all above it, iceoryx2, zenoh and the workspace, a second time. So a
//! dev-dependency is a workspace one (its features are the binary's) or has its default
//! features off.

use std::path::Path;

use test_support::workspace_root;

fn read_manifest(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

/// The workspace's member folders and their package names, from the root `Cargo.toml`.
pub(crate) fn workspace_crates(root: &Path) -> Vec<(String, String)> {
    let manifest: toml::Table = read_manifest(&root.join("Cargo.toml")).parse().expect("Cargo.toml is TOML");
    let members = manifest["workspace"]["members"].as_array().expect("workspace.members");
    members
        .iter()
        .map(|m| {
            let dir = m.as_str().expect("a member is a folder").to_owned();
            let own: toml::Table =
                read_manifest(&root.join(&dir).join("Cargo.toml")).parse().expect("a member's Cargo.toml");
            let name = own["package"]["name"].as_str().expect("package.name").to_owned();
            (dir, name)
        })
        .collect()
}

#[test]
fn every_dev_dependency_is_a_workspace_one_or_has_its_default_features_off() {
    let root = workspace_root();
    let crates = workspace_crates(&root);
    assert!(crates.len() >= 8, "too few workspace members found: {crates:?}");
    let mut checked = 0;
    for (dir, _) in &crates {
        let manifest: toml::Table = read_manifest(&root.join(dir).join("Cargo.toml")).parse().expect("TOML");
        let Some(dev) = manifest.get("dev-dependencies").and_then(toml::Value::as_table) else { continue };
        for (name, spec) in dev {
            let key = |k: &str| spec.get(k).and_then(toml::Value::as_bool);
            let sut = key("workspace") == Some(true) || key("default-features") == Some(false);
            assert!(sut, "{dir}/Cargo.toml: dev-dependency {name} = {spec} brings its default features");
            checked += 1;
        }
    }
    assert!(checked >= 5, "only {checked} dev-dependencies found: is the manifest reader broken?");
}

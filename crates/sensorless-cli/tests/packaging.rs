//! Every package's README works where it is read: on its own (the repository, crates.io) and, for the
//! libraries that include it as their crate documentation, in rustdoc. So a relative link must name a
//! file that `cargo package --list` puts in the package (and no README that rustdoc renders may have
//! one, since rustdoc resolves it against the documentation page); a link into the repository must name
//! a file that exists; and no intra-doc link (`` [`Item`] `` with no target) may be left, since it shows
//! as bracketed text on its own.

use std::path::{Path, PathBuf};
use std::process::Command;

const REPO: &str = "https://github.com/sensorless-pmsm/sensorless-pmsm/";
const RAW: &str = "https://raw.githubusercontent.com/sensorless-pmsm/sensorless-pmsm/main/";

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn cargo(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO")).args(args).current_dir(workspace()).output().expect("cargo runs");
    assert!(o.status.success(), "cargo {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// Each workspace package: its name and directory.
fn packages() -> Vec<(String, PathBuf)> {
    let meta: serde_json::Value =
        serde_json::from_str(&cargo(&["metadata", "--no-deps", "--format-version", "1", "--offline"]))
            .unwrap();
    meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let manifest = PathBuf::from(p["manifest_path"].as_str().unwrap());
            (p["name"].as_str().unwrap().to_string(), manifest.parent().unwrap().to_path_buf())
        })
        .collect()
}

/// The lines of `markdown` outside fenced code blocks.
fn prose(markdown: &str) -> impl Iterator<Item = &str> {
    let mut fenced = false;
    markdown.lines().filter(move |line| {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            return false;
        }
        !fenced
    })
}

/// The targets of the inline links `[text](target)` and `![alt](target)` of `markdown`, outside code.
fn links(markdown: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in prose(markdown) {
        let mut rest = line;
        while let Some(at) = rest.find("](") {
            let after = &rest[at + 2..];
            let end = after.find(')').unwrap_or(after.len());
            out.push(after[..end].to_string());
            rest = &after[end..];
        }
    }
    out
}

/// Intra-doc links: `` [`Item`] `` not followed by a target.
fn bare_item_links(markdown: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in prose(markdown) {
        let mut rest = line;
        while let Some(at) = rest.find("[`") {
            let after = &rest[at + 1..];
            let Some(end) = after.find("`]") else { break };
            let next = after[end + 2..].chars().next();
            if !matches!(next, Some('(' | '[' | ':')) {
                out.push(after[..end + 1].to_string());
            }
            rest = &after[end + 2..];
        }
    }
    out
}

#[test]
fn every_readme_link_resolves_in_its_package_and_in_rustdoc() {
    let root = workspace();
    let mut checked = 0;
    for (name, dir) in packages() {
        let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
        let listed = cargo(&["package", "--list", "--allow-dirty", "--offline", "-p", &name]);
        let listed: Vec<&str> = listed.lines().collect();
        assert!(listed.contains(&"README.md"), "{name}: the README is not packaged");
        let lib = std::fs::read_to_string(dir.join("src/lib.rs")).unwrap_or_default();
        let in_rustdoc = lib.contains("include_str!(\"../README.md\")");
        for link in links(&readme) {
            let target = link.split('#').next().unwrap_or_default();
            if target.is_empty() {
                continue;
            }
            if let Some(path) = link
                .strip_prefix(REPO)
                .and_then(|p| p.strip_prefix("blob/main/").or_else(|| p.strip_prefix("tree/main/")))
                .or_else(|| link.strip_prefix(RAW))
            {
                let path = path.split('#').next().unwrap();
                assert!(root.join(path).exists(), "{name}: {link} names no file of the repository");
            } else if link.starts_with("https://") || link.starts_with("http://") {
                // Another site: nothing here to check it against.
            } else {
                assert!(
                    !in_rustdoc,
                    "{name}: the relative link {link} breaks in rustdoc, which renders this README"
                );
                assert!(listed.contains(&target), "{name}: {link} is not in `cargo package --list`");
            }
            checked += 1;
        }
        let bare = bare_item_links(&readme);
        assert!(bare.is_empty(), "{name}: intra-doc links {bare:?} show as text on their own");
    }
    assert!(checked > 40, "only {checked} links checked");
}

//! Every relative link in README.md, CHANGELOG.md, config/README.md and docs/**/*.md points at
//! a file or folder that exists. Web links and `#anchor`-only links are not checked; an anchor
//! after a path is ignored (the file must exist).

use std::path::{Path, PathBuf};

/// Targets that another branch creates; a link to them is allowed until that branch lands.
/// Remove an entry once the file exists (the test says so).
const PENDING: &[&str] = &[];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn markdown_files() -> Vec<PathBuf> {
    let root = root();
    let mut out: Vec<PathBuf> = ["README.md", "CHANGELOG.md", "config/README.md"]
        .iter()
        .map(|f| root.join(f))
        .collect();
    let mut dirs = vec![root.join("docs")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "md") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The targets of `[text](target)` and `![alt](target)` outside fenced code blocks, with
/// their line numbers.
fn links(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut fenced = false;
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut rest = line;
        while let Some(at) = rest.find("](") {
            let after = &rest[at + 2..];
            let Some(end) = after.find(')') else { break };
            let target = after[..end].split_whitespace().next().unwrap_or("");
            out.push((i + 1, target.to_string()));
            rest = &after[end..];
        }
    }
    out
}

fn is_external(target: &str) -> bool {
    target.is_empty()
        || target.starts_with('#')
        || target.contains("://")
        || target.starts_with("mailto:")
}

#[test]
fn every_relative_link_in_the_docs_resolves() {
    let root = root();
    let mut dead = Vec::new();
    let mut pending_seen = Vec::new();
    let mut checked = 0;
    for file in markdown_files() {
        let Ok(text) = std::fs::read_to_string(&file) else {
            continue;
        };
        let dir = file.parent().unwrap();
        for (line, target) in links(&text) {
            if is_external(&target) {
                continue;
            }
            let path = target.split('#').next().unwrap();
            let resolved = normalise(&dir.join(path));
            checked += 1;
            if resolved.exists() {
                continue;
            }
            let rel = resolved
                .strip_prefix(&root)
                .map(|p| p.display().to_string())
                .unwrap_or_default();
            if PENDING.contains(&rel.as_str()) {
                pending_seen.push(rel);
                continue;
            }
            dead.push(format!(
                "{}:{line}: ({target}) -> {} does not exist",
                file.strip_prefix(&root).unwrap().display(),
                resolved.display()
            ));
        }
    }
    assert!(
        checked > 50,
        "only {checked} links found: is the parser broken?"
    );
    assert!(dead.is_empty(), "dead links:\n{}", dead.join("\n"));
    for p in PENDING {
        assert!(
            !root.join(p).exists(),
            "{p} exists now: remove it from PENDING in tests/docs_links.rs"
        );
    }
}

/// `a/b/../c` -> `a/c` without touching the file system (the target may not exist).
fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            std::path::Component::ParentDir => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

#[test]
fn the_link_parser_finds_links_and_skips_code() {
    let text =
        "see [a](x.md) and ![b](img/y.png#top)\n```\n[c](not-a-link.md)\n```\n[d](https://e)";
    let got: Vec<String> = links(text).into_iter().map(|(_, t)| t).collect();
    assert_eq!(got, ["x.md", "img/y.png#top", "https://e"]);
}

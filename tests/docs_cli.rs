//! docs/reference/cli.md is the `--help` of `spfc` and of every subcommand, as the binary
//! prints it from its clap definitions. When a flag or its text changes, regenerate it:
//!
//!     SPFC_BLESS=1 cargo test --test docs_cli
//!
//! and commit the new file with the change.

use std::path::PathBuf;
use std::process::Command;

const HEADER: &str = "# Command-line reference\n\n\
<!-- Generated from the clap definitions by tests/docs_cli.rs; do not edit by hand.\n     \
Regenerate: SPFC_BLESS=1 cargo test --test docs_cli -->\n\n\
Every `spfc` command with its flags, as `spfc COMMAND --help` prints them. Units and signs\n\
are explained once in [conventions](conventions.md); the agent, formation and scenario files\n\
have their own references ([agent file](agent-file.md), [formation file](formation-file.md),\n\
[scenario file](scenario-file.md)). `latency-hist` has its own page: [latency](latency.md).\n";

fn help(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_spfc"))
        .args(args)
        .env_remove("COLUMNS")
        .output()
        .expect("run spfc");
    assert!(out.status.success(), "spfc {args:?} failed: {out:?}");
    String::from_utf8(out.stdout).expect("help is UTF-8")
}

/// The subcommand names in the `Commands:` section of `spfc --help` (clap lists visible ones
/// only, so the hidden `guard` is left out), without clap's own `help`.
fn subcommands(top: &str) -> Vec<String> {
    top.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter(|l| l.starts_with("  ") && !l.starts_with("   "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| *n != "help")
        .map(str::to_string)
        .collect()
}

fn render() -> String {
    let top = help(&["--help"]);
    let mut doc = String::from(HEADER);
    doc.push_str("\n## `spfc`\n\n```text\n");
    doc.push_str(top.trim_end());
    doc.push_str("\n```\n");
    let subs = subcommands(&top);
    assert!(subs.len() >= 15, "too few subcommands parsed: {subs:?}");
    for sub in subs {
        doc.push_str(&format!("\n## `spfc {sub}`\n\n```text\n"));
        doc.push_str(help(&[&sub, "--help"]).trim_end());
        doc.push_str("\n```\n");
    }
    doc
}

#[test]
fn cli_reference_matches_the_help_the_binary_prints() {
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs/reference/cli.md");
    let want = render();
    if std::env::var_os("SPFC_BLESS").is_some() {
        std::fs::write(&file, &want).unwrap();
        return;
    }
    let have = std::fs::read_to_string(&file).unwrap_or_default();
    if have != want {
        let first = have
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(have.lines().count().min(want.lines().count()));
        panic!(
            "docs/reference/cli.md is stale (first difference at line {}:\n  file: {:?}\n  help: {:?}).\n\
             Regenerate it with `SPFC_BLESS=1 cargo test --test docs_cli` and commit it.",
            first + 1,
            have.lines().nth(first).unwrap_or("(end of file)"),
            want.lines().nth(first).unwrap_or("(end of help)"),
        );
    }
}

#[test]
fn help_text_tells_no_development_history() {
    let doc = render();
    for (i, line) in doc.lines().enumerate() {
        let lower = line.to_lowercase();
        let bad = lower
            .match_indices("issue ")
            .any(|(at, m)| lower[at + m.len()..].starts_with(|c: char| c.is_ascii_digit()));
        assert!(!bad, "--help line {}: {line}", i + 1);
        for word in ["this machine", "this sandbox", "session"] {
            assert!(!lower.contains(word), "--help line {}: {line}", i + 1);
        }
    }
}

//! The runnable commands of docs/guide/lab-bring-up.md: its fenced ```sh blocks whose first
//! line is `# rehearsal: HOST`, so tests run the guide's own commands and a command changed in
//! the guide and not in the code (or the other way round) fails.
#![allow(dead_code)]

use std::path::Path;

/// The guide, as the tests read it.
pub fn text() -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/guide/lab-bring-up.md");
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The blocks marked for `host`, in order, each without its marker line; comments after a
/// command (`  # …`) are kept (the shell ignores them).
pub fn blocks(host: &str) -> Vec<String> {
    let mut out = Vec::new();
    let text = text();
    let mut lines = text.lines();
    while let Some(l) = lines.next() {
        if l.trim() != "```sh" {
            continue;
        }
        let body: Vec<&str> = lines.by_ref().take_while(|l| l.trim() != "```").collect();
        if body.first().map(|f| f.trim()) == Some(&format!("# rehearsal: {host}")) {
            out.push(body[1..].join("\n") + "\n");
        }
    }
    out
}

/// `text` with each placeholder replaced, longest first (so `NETBOOK1_IP` is not cut by a
/// shorter one); panics when a placeholder of the guide is left.
pub fn substitute(text: &str, with: &[(&str, String)]) -> String {
    let mut pairs: Vec<&(&str, String)> = with.iter().collect();
    pairs.sort_by_key(|(k, _)| std::cmp::Reverse(k.len()));
    let mut t = text.to_string();
    for (k, v) in pairs {
        t = t.replace(k, v);
    }
    for left in [
        "MOTIVE_IP",
        "STATION_IP",
        "NETBOOK",
        "SERIAL",
        "LAB",
        "LOGS",
        "TOKEN",
        "robotN",
    ] {
        assert!(!t.contains(left), "placeholder {left} left in:\n{t}");
    }
    t
}

/// A guide block as root runs it in a test: `sudo -u spfc CMD` as the service's user
/// (setpriv, which keeps no login session), `sudo CMD` as is.
pub fn as_root(block: &str) -> String {
    block
        .replace(
            "sudo -u spfc ",
            "setpriv --reuid=spfc --regid=spfc --init-groups ",
        )
        .replace("sudo ", "")
}

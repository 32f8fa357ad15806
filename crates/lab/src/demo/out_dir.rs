//! The demo's output folder: made absolute (agents run with it as their working folder), and
//! never a folder that `spfc demo` did not make — a user's folder is refused, not deleted.

use std::path::{Path, PathBuf};

/// The file that marks a folder as one `spfc demo` made (and may therefore clear).
pub const MARKER: &str = ".spfc-demo";

/// Make `out` ready for a run and return it absolute. An existing folder is cleared only if it
/// holds the marker (an earlier demo's) or is empty; anything else is an error naming it.
pub fn prepare(out: &Path) -> Result<PathBuf, String> {
    let shown = out.display();
    match std::fs::read_dir(out) {
        Ok(mut entries) => {
            let empty = entries.next().is_none();
            if !empty && !out.join(MARKER).is_file() {
                return Err(format!(
                    "--out {shown}: the folder exists and was not made by spfc demo (no {MARKER} \
                     in it); choose another folder or remove it yourself"
                ));
            }
            if !empty {
                std::fs::remove_dir_all(out).map_err(|e| format!("--out {shown}: {e}"))?;
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotADirectory => {
            return Err(format!("--out {shown}: not a folder"));
        }
        Err(e) => return Err(format!("--out {shown}: {e}")),
    }
    std::fs::create_dir_all(out).map_err(|e| format!("--out {shown}: {e}"))?;
    std::fs::write(
        out.join(MARKER),
        "Made by spfc demo: the next run with this --out clears this folder.\n",
    )
    .map_err(|e| format!("--out {shown}: {e}"))?;
    std::fs::canonicalize(out).map_err(|e| format!("--out {shown}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("spfc-outdir-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_users_folder_is_refused_and_left_alone() {
        let d = scratch("user");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("thesis.tex"), "mine").unwrap();
        let e = prepare(&d).unwrap_err();
        assert!(e.contains("was not made by spfc demo"), "{e}");
        assert_eq!(
            std::fs::read_to_string(d.join("thesis.tex")).unwrap(),
            "mine"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_earlier_demo_folder_is_cleared_and_the_result_is_absolute() {
        let d = scratch("demo");
        let first = prepare(&d).unwrap();
        assert!(first.is_absolute());
        std::fs::write(first.join("agent1.log"), "old").unwrap();
        let again = prepare(&d).unwrap();
        assert_eq!(first, again);
        assert!(!again.join("agent1.log").exists());
        assert!(again.join(MARKER).is_file());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_relative_folder_becomes_absolute() {
        let rel = PathBuf::from(format!("target/spfc-outdir-rel-{}", std::process::id()));
        let abs = prepare(&rel).unwrap();
        assert!(
            abs.is_absolute() && abs.ends_with(&rel),
            "{}",
            abs.display()
        );
        let _ = std::fs::remove_dir_all(&abs);
    }
}

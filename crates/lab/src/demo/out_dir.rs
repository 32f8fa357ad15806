//! The output folder of `spfc demo`, `spfc sim` and `spfc sweep`: by default a new one named
//! for the scenario and the time ([`fresh`]), so a run never clears an earlier one; an explicit
//! `--out` is made absolute (agents run with it as their working folder), and never a folder
//! that spfc did not make — a user's folder is refused, not deleted.

use std::path::{Path, PathBuf};

/// The file that marks a folder as one `spfc demo`, `sim` or `sweep` made (and may therefore
/// clear).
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
                    "--out {shown}: the folder exists and was not made by spfc demo, sim or sweep \
                     (no {MARKER} in it); choose another folder or remove it yourself"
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
        "Made by spfc: the next run with this --out clears this folder.\n",
    )
    .map_err(|e| format!("--out {shown}: {e}"))?;
    std::fs::canonicalize(out).map_err(|e| format!("--out {shown}: {e}"))
}

/// A folder under `root` that does not exist yet: `NAME-YYYYMMDD-HHMMSS` (UTC), with `-2`,
/// `-3`, … when runs start within the same second.
pub fn fresh(root: &Path, name: &str) -> PathBuf {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let base = format!("{name}-{}", stamp(now));
    let mut dir = root.join(&base);
    let mut n = 2;
    while dir.exists() {
        dir = root.join(format!("{base}-{n}"));
        n += 1;
    }
    dir
}

/// `YYYYMMDD-HHMMSS` of a UNIX time (s), UTC.
pub fn stamp(unix_s: u64) -> String {
    let (days, secs) = (unix_s / 86_400, unix_s % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant, "chrono-Compatible Low-Level Date
    // Algorithms", days_from_civil's inverse).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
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
        assert!(e.contains("was not made by spfc demo, sim or sweep"), "{e}");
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

    #[test]
    fn stamps_are_utc_calendar_dates() {
        assert_eq!(stamp(0), "19700101-000000");
        // 2000-02-29 12:34:56 UTC: 11016 days after the epoch (30 years, 7 of them leap,
        // plus 31 + 28 days) and 45296 s.
        assert_eq!(stamp(11_016 * 86_400 + 45_296), "20000229-123456");
        // 2026-12-24 00:00:00 UTC = 1798070400 (`date -ud @1798070400`).
        assert_eq!(stamp(1_798_070_400), "20261224-000000");
    }

    #[test]
    fn a_fresh_folder_never_names_an_existing_one() {
        let root = scratch("fresh");
        let a = fresh(&root, "triangle");
        std::fs::create_dir_all(&a).unwrap();
        let b = fresh(&root, "triangle");
        assert_ne!(a, b);
        assert!(!b.exists());
        assert!(
            a.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("triangle-"),
            "{}",
            a.display()
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}

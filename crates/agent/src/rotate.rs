//! Keep the evidence: a start never overwrites the previous run's logs. Whatever an earlier run
//! left in the log folder (telemetry, latency log, summary, recordings) moves into
//! `previous/run-<unix seconds of its last write>/` first; the newest [`KEEP`] such folders stay.

use std::path::{Path, PathBuf};

/// Previous runs kept beside the current one.
pub const KEEP: usize = 10;

/// Files a run writes into its log folder.
const FILES: [&str; 4] = ["telemetry.csv", "latency.hlog", "summary.json", "run.mcap"];

/// Move the previous run's files (regular files only: a link a user placed stays) into
/// `dir/previous/run-N/`. Returns that folder, or `None` when there was nothing to keep.
pub fn previous_run(dir: &Path) -> std::io::Result<Option<PathBuf>> {
    let found: Vec<PathBuf> = FILES
        .iter()
        .map(|f| dir.join(f))
        .filter(|p| std::fs::symlink_metadata(p).is_ok_and(|m| m.file_type().is_file()))
        .collect();
    if found.is_empty() {
        return Ok(None);
    }
    let stamp = found
        .iter()
        .filter_map(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok())
        .max()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_secs());
    let previous = dir.join("previous");
    // Runs within one second get a counter above every one already there (pruning may have
    // freed a lower one, which would then sort as the oldest and be deleted first).
    let same_second: Vec<u64> = runs(&previous)
        .into_iter()
        .filter(|(s, _, _)| *s == stamp)
        .map(|(_, k, _)| k)
        .collect();
    let to = match same_second.iter().max() {
        None => previous.join(format!("run-{stamp}")),
        Some(k) => previous.join(format!("run-{stamp}-{}", k + 1)),
    };
    std::fs::create_dir_all(&to)?;
    for f in &found {
        if let Some(name) = f.file_name() {
            std::fs::rename(f, to.join(name))?;
        }
    }
    prune(&previous);
    Ok(Some(to))
}

/// The `run-*` folders as (seconds, same-second counter, path).
fn runs(previous: &Path) -> Vec<(u64, u64, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(previous) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let mut parts = name.strip_prefix("run-")?.split('-');
            let secs = parts.next()?.parse().ok()?;
            let k = parts.next().map_or(Some(0), |k| k.parse().ok())?;
            Some((secs, k, e.path()))
        })
        .collect()
}

/// Delete the oldest `run-*` folders beyond [`KEEP`].
fn prune(previous: &Path) {
    let mut all = runs(previous);
    all.sort();
    let extra = all.len().saturating_sub(KEEP);
    for (_, _, p) in all.into_iter().take(extra) {
        let _ = std::fs::remove_dir_all(p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_start_moves_the_previous_logs_aside_and_keeps_ten() {
        let d = std::env::temp_dir().join(format!("spfc-rotate-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        assert_eq!(previous_run(&d).unwrap(), None);
        for i in 0..12 {
            std::fs::write(d.join("telemetry.csv"), format!("run {i}")).unwrap();
            std::fs::write(d.join("summary.json"), "{}").unwrap();
            let kept = previous_run(&d).unwrap().unwrap();
            assert_eq!(
                std::fs::read_to_string(kept.join("telemetry.csv")).unwrap(),
                format!("run {i}")
            );
            assert!(!d.join("telemetry.csv").exists());
        }
        assert_eq!(std::fs::read_dir(d.join("previous")).unwrap().count(), KEEP);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_link_the_user_placed_is_left_alone() {
        let d = std::env::temp_dir().join(format!("spfc-rotate-link-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        std::os::unix::fs::symlink("/dev/null", d.join("telemetry.csv")).unwrap();
        assert_eq!(previous_run(&d).unwrap(), None);
        assert!(d.join("telemetry.csv").is_symlink());
        let _ = std::fs::remove_dir_all(&d);
    }
}

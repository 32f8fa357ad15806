//! The operator's command number, persisted: the last one an agent acted on (its state file)
//! and the last one a station sent (`station.number`). Both must survive a restart, or a
//! replayed command would be taken again.

/// The operator number this agent last acted on, from its state file (0 if there is none
/// yet). An unreadable or garbled file is an error: starting from 0 would take replays.
pub fn load_operator_number(file: &std::path::Path) -> Result<u64, String> {
    match std::fs::read_to_string(file) {
        Ok(t) => t.trim().parse::<u64>().map_err(|_| {
            format!(
                "{}: expected the last operator number (decimal), found {:?}; if the folder was \
                 damaged, write the station's current number into it (never 0)",
                file.display(),
                t.trim()
            )
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(0),
        Err(e) => Err(format!("{}: {e}", file.display())),
    }
}

/// Write `n` to `file` durably (temporary file, fsync, rename), so a crash leaves the old or
/// the new number, never a torn one.
pub fn store_operator_number(file: &std::path::Path, n: u64) -> std::io::Result<()> {
    use std::io::Write;
    if let Some(d) = file.parent() {
        std::fs::create_dir_all(d)?;
    }
    let tmp = file.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp)?;
    writeln!(f, "{n}")?;
    f.sync_all()?;
    std::fs::rename(&tmp, file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_operator_number_survives_a_restart_and_garbage_is_an_error() {
        let d = std::env::temp_dir().join(format!("spfc-opnum-{}", std::process::id()));
        let f = d.join("state/operator.last");
        let _ = std::fs::remove_dir_all(&d);
        assert_eq!(load_operator_number(&f), Ok(0));
        store_operator_number(&f, 1_700_000_000_123).unwrap();
        assert_eq!(load_operator_number(&f), Ok(1_700_000_000_123));
        std::fs::write(&f, "x12").unwrap();
        let e = load_operator_number(&f).unwrap_err();
        assert!(e.contains("expected the last operator number"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}

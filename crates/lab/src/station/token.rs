//! The operator token kept in a file (`spfc station --token-file`), so a restarted station
//! takes the same token and the operator's open page (and bookmark) keep working.

use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::Path;

/// The token in `file`, or a fresh one written there (mode 0600) when the file is missing.
/// A file readable by others, or one that holds no token, is refused with the fix.
pub fn load_or_create(file: &Path) -> Result<String, String> {
    let shown = file.display();
    match std::fs::read_to_string(file) {
        Ok(text) => {
            let mode = std::fs::metadata(file)
                .map_err(|e| format!("{shown}: {e}"))?
                .permissions()
                .mode();
            if mode & 0o077 != 0 {
                return Err(format!(
                    "{shown}: mode {:03o}: the operator token must be readable by its owner \
                     only (chmod 600 {shown})",
                    mode & 0o777
                ));
            }
            let t = text.trim();
            if t.len() < 16 || !t.bytes().all(|b| b.is_ascii_alphanumeric()) {
                return Err(format!(
                    "{shown}: not an operator token (16 or more letters and digits); delete \
                     it and a fresh one is made"
                ));
            }
            Ok(t.to_string())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let t = spfc_wire::to_hex32(&crate::operator::random_key()?)[..32].to_string();
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .mode(0o600)
                .open(file)
                .map_err(|e| format!("{shown}: {e}"))?;
            writeln!(f, "{t}")
                .and_then(|()| f.sync_all())
                .map_err(|e| format!("{shown}: {e}"))?;
            Ok(t)
        }
        Err(e) => Err(format!("{shown}: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_is_made_once_kept_and_guarded() {
        let dir = std::env::temp_dir().join(format!("spfc-token-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("station.token");
        let t = load_or_create(&f).unwrap();
        assert_eq!(t.len(), 32);
        let mode = std::fs::metadata(&f).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        assert_eq!(load_or_create(&f).unwrap(), t, "a restart keeps the token");
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = load_or_create(&f).unwrap_err();
        assert!(e.contains("chmod 600"), "{e}");
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)).unwrap();
        std::fs::write(&f, "short\n").unwrap();
        assert!(
            load_or_create(&f)
                .unwrap_err()
                .contains("not an operator token")
        );
        let e = load_or_create(&dir.join("no/such/dir/t")).unwrap_err();
        assert!(e.contains("no/such/dir"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

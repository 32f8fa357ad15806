//! Reading a formation's key files safely: the group key (HMAC of the state
//! messages, every agent holds it), the station's public key (verifies the operator's plans
//! and commands, every agent holds it) and the station's secret key (signs them, the operator's
//! station alone holds it).
//!
//! Secret key files must be readable by their owner only (mode 0600 or stricter; the error
//! gives the `chmod` to run). An all-zero key, or one of the test keys this repository ships
//! (published, so no secret), is refused unless the formation file says `test_keys = true`,
//! which only the emulated-lab formations under `config/` do.

use spfc_wire::{self as peer, KEY_LEN};
use std::path::Path;

/// The group keys of the shipped demo formations.
const SHIPPED_GROUP_KEYS: [&str; 3] = [
    include_str!("../../../config/triangle/formation.key"),
    include_str!("../../../config/six/formation.key"),
    include_str!("../../../config/twelve/formation.key"),
];
/// The shipped test station key pair (secret seed, public key).
pub const TEST_STATION_SEED: &str = include_str!("../../../config/test-station.key");
const TEST_STATION_PUBLIC: &str = include_str!("../../../config/test-station.pub");

/// Why a key file cannot be used; the text says what to do.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyFileError {
    #[error("cannot read {file}: {why}")]
    Unreadable { file: String, why: String },
    #[error("{file}: {why}")]
    Malformed { file: String, why: String },
    #[error(
        "{file} is mode {mode:03o}: a secret key must be readable by its owner only; run `chmod 600 {file}`"
    )]
    Permissions { file: String, mode: u32 },
    #[error(
        "{file} holds {what}: refused outside the emulated lab (make lab keys with `spfc keygen --formation DIR`, or set test_keys = true in the formation file for a test formation)"
    )]
    TestKey { file: String, what: &'static str },
    #[error("{file} is not an Ed25519 public key (not a curve point, or a weak small-order one)")]
    BadPublicKey { file: String },
}

fn is_shipped(bytes: &[u8; KEY_LEN], list: &[&str]) -> bool {
    list.iter()
        .any(|t| peer::parse_hex32(t).is_ok_and(|k| k == *bytes))
}

/// The 32 bytes of a key file, after the checks: `secret` files must be mode 0600, and test
/// keys are refused unless `test_keys`.
fn read(file: &Path, secret: bool, test_keys: bool) -> Result<[u8; KEY_LEN], KeyFileError> {
    let name = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|e| KeyFileError::Unreadable {
        file: name.clone(),
        why: e.to_string(),
    })?;
    let bytes = peer::parse_hex32(&text).map_err(|e| KeyFileError::Malformed {
        file: name.clone(),
        why: e.to_string(),
    })?;
    if test_keys {
        return Ok(bytes);
    }
    if secret {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(file)
            .map_err(|e| KeyFileError::Unreadable {
                file: name.clone(),
                why: e.to_string(),
            })?
            .permissions()
            .mode()
            & 0o777;
        if mode & 0o077 != 0 {
            return Err(KeyFileError::Permissions { file: name, mode });
        }
    }
    let what = if bytes == [0; KEY_LEN] {
        Some("an all-zero key")
    } else if is_shipped(&bytes, &SHIPPED_GROUP_KEYS) {
        Some("a test group key shipped with spfc")
    } else if is_shipped(&bytes, &[TEST_STATION_SEED, TEST_STATION_PUBLIC]) {
        Some("the test station key shipped with spfc")
    } else {
        None
    };
    match what {
        Some(what) => Err(KeyFileError::TestKey { file: name, what }),
        None => Ok(bytes),
    }
}

/// The group key (secret).
pub fn group_key(file: &Path, test_keys: bool) -> Result<peer::Key, KeyFileError> {
    read(file, true, test_keys).map(|b| peer::Key::new(&b))
}

/// The station's public key (not secret: any mode).
pub fn operator_key(file: &Path, test_keys: bool) -> Result<peer::OperatorKey, KeyFileError> {
    let b = read(file, false, test_keys)?;
    peer::OperatorKey::from_bytes(&b).ok_or(KeyFileError::BadPublicKey {
        file: file.display().to_string(),
    })
}

/// The station's signing key (secret).
pub fn station_key(file: &Path, test_keys: bool) -> Result<peer::StationKey, KeyFileError> {
    read(file, true, test_keys).map(|b| peer::StationKey::from_seed(&b))
}

/// The shipped test station key, for formations built in code (tests, generators).
pub fn test_station() -> peer::StationKey {
    let seed = peer::parse_hex32(TEST_STATION_SEED).unwrap_or([1; KEY_LEN]);
    peer::StationKey::from_seed(&seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("spfc-keys-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write(file: &Path, text: &str, mode: u32) {
        std::fs::write(file, text).unwrap();
        std::fs::set_permissions(file, std::fs::Permissions::from_mode(mode)).unwrap();
    }

    #[test]
    fn secret_files_must_be_0600_and_the_error_says_the_chmod() {
        let d = dir("mode");
        let f = d.join("formation.key");
        write(&f, &"ab".repeat(32), 0o644);
        let e = group_key(&f, false).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{} is mode 644: a secret key must be readable by its owner only; run `chmod 600 {}`",
                f.display(),
                f.display()
            )
        );
        write(&f, &"ab".repeat(32), 0o600);
        assert!(group_key(&f, false).is_ok());
        write(&f, &"ab".repeat(32), 0o400);
        assert!(group_key(&f, false).is_ok());
        // A public key may be world-readable.
        let p = d.join("station.pub");
        write(&p, TEST_STATION_PUBLIC, 0o644);
        assert!(operator_key(&p, true).is_ok());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn zero_and_shipped_keys_are_refused_unless_test_keys() {
        let d = dir("test");
        let f = d.join("k");
        for (text, what) in [
            ("00".repeat(32), "an all-zero key"),
            (
                SHIPPED_GROUP_KEYS[0].to_string(),
                "a test group key shipped with spfc",
            ),
            (
                SHIPPED_GROUP_KEYS[2].to_string(),
                "a test group key shipped with spfc",
            ),
            (
                TEST_STATION_SEED.to_string(),
                "the test station key shipped with spfc",
            ),
        ] {
            write(&f, &text, 0o600);
            assert_eq!(
                group_key(&f, false).unwrap_err(),
                KeyFileError::TestKey {
                    file: f.display().to_string(),
                    what
                }
            );
            assert!(group_key(&f, true).is_ok());
        }
        write(&f, TEST_STATION_PUBLIC, 0o644);
        assert!(matches!(
            operator_key(&f, false),
            Err(KeyFileError::TestKey { .. })
        ));
        assert_eq!(operator_key(&f, true).unwrap(), test_station().public());
        // The all-zero public key is a weak point even with test keys allowed.
        write(&f, &"00".repeat(32), 0o644);
        assert!(matches!(
            operator_key(&f, true),
            Err(KeyFileError::BadPublicKey { .. })
        ));
        let _ = std::fs::remove_dir_all(&d);
    }
}

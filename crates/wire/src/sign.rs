//! The operator's signature: Ed25519 (RFC 8032) with the station key, so that holding the
//! group key (every netbook does) is not enough to plan, stop or resume the formation.
//!
//! The station alone holds the 32-byte secret seed ([`StationKey`]); every agent holds the
//! 32-byte public key ([`OperatorKey`]), named in the formation file. Verification is
//! `verify_strict` (no small-order keys, canonical `S`), so one message has one valid
//! signature and a signature cannot be altered into another valid one.

use super::{Error, KEY_LEN};
use ed25519_dalek::{Signature, Signer, SigningKey, VerifyingKey};

/// Length of an Ed25519 signature.
pub const SIG_LEN: usize = 64;

/// The public half of the station key: verifies operator datagrams. `Debug` shows it (public).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OperatorKey {
    key: VerifyingKey,
}

impl OperatorKey {
    /// The key from its 32 bytes; `None` if they are not a point of the curve or are a weak
    /// (small-order) key that would verify forged signatures.
    pub fn from_bytes(bytes: &[u8; KEY_LEN]) -> Option<OperatorKey> {
        let key = VerifyingKey::from_bytes(bytes).ok()?;
        (!key.is_weak()).then_some(OperatorKey { key })
    }

    pub fn to_bytes(&self) -> [u8; KEY_LEN] {
        self.key.to_bytes()
    }

    /// Strict Ed25519 verification of `sig` over `data`.
    pub fn verify(&self, data: &[u8], sig: &[u8]) -> Result<(), Error> {
        let sig: &[u8; SIG_LEN] = sig.try_into().map_err(|_| Error::BadSignature)?;
        self.key
            .verify_strict(data, &Signature::from_bytes(sig))
            .map_err(|_| Error::BadSignature)
    }
}

/// The station's signing key (the secret 32-byte seed). `Debug` never shows it.
#[derive(Clone)]
pub struct StationKey {
    key: SigningKey,
}

impl core::fmt::Debug for StationKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("StationKey(<secret>)")
    }
}

impl StationKey {
    /// The key from its secret seed (RFC 8032 §5.1.5).
    pub fn from_seed(seed: &[u8; KEY_LEN]) -> StationKey {
        StationKey {
            key: SigningKey::from_bytes(seed),
        }
    }

    /// The public half, for the formation file.
    pub fn public(&self) -> OperatorKey {
        OperatorKey {
            key: self.key.verifying_key(),
        }
    }

    pub fn sign(&self, data: &[u8]) -> [u8; SIG_LEN] {
        self.key.sign(data).to_bytes()
    }
}

/// Check the framing of an operator datagram of `kind` exactly `expected` bytes long, then its
/// signature. On `Ok` every byte is the station's.
pub(crate) fn check_signed(
    bytes: &[u8],
    kind: u8,
    expected: usize,
    key: &OperatorKey,
) -> Result<(), Error> {
    if bytes.len() != expected {
        return Err(Error::BadLength {
            len: bytes.len(),
            expected,
        });
    }
    super::check_header(bytes, kind)?;
    let (body, sig) = bytes.split_at(expected - SIG_LEN);
    key.verify(body, sig)
}

/// Append the signature over `buf[..len - SIG_LEN]` into `buf[len - SIG_LEN..len]`.
pub(crate) fn seal_signed(buf: &mut [u8], len: usize, key: &StationKey) {
    let (body, rest) = buf[..len].split_at_mut(len - SIG_LEN);
    rest.copy_from_slice(&key.sign(body));
}

/// The station key of the golden test datagrams: seed bytes 0x00, 0x01, …, 0x1f.
#[cfg(test)]
pub(crate) fn golden_station() -> StationKey {
    let mut k = [0u8; 32];
    for (i, b) in k.iter_mut().enumerate() {
        *b = i as u8;
    }
    StationKey::from_seed(&k)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    // RFC 8032 §7.1, TEST 2: one-byte message 0x72.
    #[test]
    fn ed25519_matches_rfc8032_test_2() {
        let seed: [u8; 32] =
            hex("4ccd089b28ff96da9db6c346ec114e0f5b8a319f35aba624da8cf6ed4fb8a6fb")
                .try_into()
                .unwrap();
        let k = StationKey::from_seed(&seed);
        assert_eq!(
            k.public().to_bytes().to_vec(),
            hex("3d4017c3e843895a92b70aa74d1b7ebc9c982ccf2ec4968cc0cd55f12af4660c")
        );
        let want = hex(
            "92a009a9f0d4cab8720e820b5f642540a2b27b5416503f8fb3762223ebdb69da\
             085ac1e43e15996e458f3613d0f11d8c387b2eaeb4302aeeb00d291612bb0c00",
        );
        assert_eq!(k.sign(&[0x72]).to_vec(), want);
        assert_eq!(k.public().verify(&[0x72], &want), Ok(()));
        assert_eq!(k.public().verify(&[0x73], &want), Err(Error::BadSignature));
        assert_eq!(
            k.public().verify(&[0x72], &want[..63]),
            Err(Error::BadSignature)
        );
        assert_eq!(format!("{k:?}"), "StationKey(<secret>)");
    }

    #[test]
    fn weak_and_invalid_public_keys_are_refused() {
        // The identity point (small order): verifies forged signatures under a lax check.
        let mut identity = [0u8; 32];
        identity[0] = 1;
        assert!(OperatorKey::from_bytes(&identity).is_none());
        assert!(OperatorKey::from_bytes(&[0u8; 32]).is_none());
        let k = StationKey::from_seed(&[9; 32]).public();
        assert_eq!(OperatorKey::from_bytes(&k.to_bytes()), Some(k));
    }
}

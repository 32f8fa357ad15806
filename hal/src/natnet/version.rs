//! The NatNet bitstream version. Every layout switch is at a major.minor boundary (2.1, 2.3,
//! 2.6, 2.7, 2.9, 2.11, 3.0, 4.0, 4.1, 4.2), so build and revision are kept only for display.

use std::fmt;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Version {
    pub major: u8,
    pub minor: u8,
}

impl Version {
    pub const V2_5: Version = Version::new(2, 5);
    pub const V2_10: Version = Version::new(2, 10);
    pub const V3_0: Version = Version::new(3, 0);
    pub const V3_1: Version = Version::new(3, 1);
    pub const V4_0: Version = Version::new(4, 0);
    pub const V4_1: Version = Version::new(4, 1);

    pub const fn new(major: u8, minor: u8) -> Self {
        Version { major, minor }
    }

    /// `true` if this version is `major.minor` or later.
    pub fn at_least(self, major: u8, minor: u8) -> bool {
        self >= Version::new(major, minor)
    }

    /// From the 4-byte `NatNetVersion` field of `sSender` (major, minor, build, revision).
    pub fn from_bytes(b: [u8; 4]) -> Self {
        Version::new(b[0], b[1])
    }

    pub fn to_bytes(self) -> [u8; 4] {
        [self.major, self.minor, 0, 0]
    }
}

impl fmt::Display for Version {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

/// `"M.m"` (or `"M.m.b.r"`, build and revision ignored) could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("expected a NatNet version like 3.1 or 4.1, got {0:?}")]
pub struct ParseVersionError(pub String);

impl std::str::FromStr for Version {
    type Err = ParseVersionError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || ParseVersionError(s.to_string());
        let mut it = s.trim().split('.');
        let major = it.next().and_then(|p| p.parse().ok()).ok_or_else(err)?;
        let minor = it.next().and_then(|p| p.parse().ok()).ok_or_else(err)?;
        if it.count() > 2 {
            return Err(err());
        }
        Ok(Version::new(major, minor))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_order_by_major_then_minor() {
        // 2.10 is later than 2.9: a string compare would get this wrong.
        assert!(Version::V2_10 > Version::new(2, 9));
        assert!(Version::V3_0.at_least(2, 11));
        assert!(!Version::V4_0.at_least(4, 1));
    }

    #[test]
    fn parses_dotted_versions() {
        assert_eq!("4.1".parse(), Ok(Version::V4_1));
        assert_eq!("3.0.0.0".parse(), Ok(Version::V3_0));
        assert!("4".parse::<Version>().is_err());
        assert!("4.x".parse::<Version>().is_err());
        assert!("1.2.3.4.5".parse::<Version>().is_err());
    }
}

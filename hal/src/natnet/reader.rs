//! Bounds-checked little-endian cursor over untrusted bytes, and its writing twin.
//! Every read either returns a value or `Error::Truncated`; nothing here can panic.

use super::Error;

#[derive(Debug, Clone)]
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

macro_rules! le {
    ($name:ident, $t:ty) => {
        pub(crate) fn $name(&mut self) -> Result<$t, Error> {
            const N: usize = std::mem::size_of::<$t>();
            let b = self.take(N)?;
            let mut a = [0u8; N];
            a.copy_from_slice(b);
            Ok(<$t>::from_le_bytes(a))
        }
    };
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }
    pub(crate) fn pos(&self) -> usize {
        self.pos
    }
    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], Error> {
        let end = self.pos.checked_add(n).ok_or(Error::Truncated(self.pos))?;
        let s = self
            .buf
            .get(self.pos..end)
            .ok_or(Error::Truncated(self.pos))?;
        self.pos = end;
        Ok(s)
    }
    /// The bytes from `start` up to the current position.
    pub(crate) fn since(&self, start: usize) -> &'a [u8] {
        self.buf.get(start..self.pos).unwrap_or(&[])
    }
    pub(crate) fn skip(&mut self, n: usize) -> Result<(), Error> {
        self.take(n).map(|_| ())
    }
    le!(u8, u8);
    le!(i16, i16);
    le!(u16, u16);
    le!(i32, i32);
    le!(u32, u32);
    le!(u64, u64);
    le!(f32, f32);
    le!(f64, f64);
    pub(crate) fn vec3(&mut self) -> Result<[f32; 3], Error> {
        Ok([self.f32()?, self.f32()?, self.f32()?])
    }
    pub(crate) fn quat(&mut self) -> Result<[f32; 4], Error> {
        Ok([self.f32()?, self.f32()?, self.f32()?, self.f32()?])
    }
    /// A count that must be ≥ 0 and whose elements (at least `min_elem` bytes each) fit in
    /// what is left; this stops a garbage count from driving a long loop.
    pub(crate) fn count(&mut self, min_elem: usize) -> Result<usize, Error> {
        let at = self.pos;
        let n = self.i32()?;
        let ok = usize::try_from(n)
            .ok()
            .filter(|&c| c.saturating_mul(min_elem) <= self.remaining());
        ok.ok_or(Error::Count { count: n, at })
    }
    /// A NUL-terminated string; returns the bytes before the NUL.
    pub(crate) fn cstr(&mut self) -> Result<&'a [u8], Error> {
        let rest = self.buf.get(self.pos..).unwrap_or(&[]);
        let n = rest
            .iter()
            .position(|&b| b == 0)
            .ok_or(Error::Unterminated(self.pos))?;
        let s = self.take(n)?;
        self.skip(1)?;
        Ok(s)
    }
}

/// Bounds-checked little-endian writer into a caller's buffer.
pub(crate) struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

macro_rules! put {
    ($name:ident, $t:ty) => {
        pub(crate) fn $name(&mut self, v: $t) -> Result<(), Error> {
            self.bytes(&v.to_le_bytes())
        }
    };
}

impl<'a> Writer<'a> {
    pub(crate) fn new(buf: &'a mut [u8]) -> Self {
        Writer { buf, pos: 0 }
    }
    pub(crate) fn pos(&self) -> usize {
        self.pos
    }
    pub(crate) fn bytes(&mut self, b: &[u8]) -> Result<(), Error> {
        let end = self.pos.checked_add(b.len()).ok_or(Error::BufferTooSmall)?;
        self.buf
            .get_mut(self.pos..end)
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(b);
        self.pos = end;
        Ok(())
    }
    pub(crate) fn zeros(&mut self, n: usize) -> Result<(), Error> {
        let end = self.pos.checked_add(n).ok_or(Error::BufferTooSmall)?;
        self.buf
            .get_mut(self.pos..end)
            .ok_or(Error::BufferTooSmall)?
            .fill(0);
        self.pos = end;
        Ok(())
    }
    /// Overwrite 4 bytes already written at `at` (used for 4.1 section sizes).
    pub(crate) fn patch_i32(&mut self, at: usize, v: i32) -> Result<(), Error> {
        self.buf
            .get_mut(at..at + 4)
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(&v.to_le_bytes());
        Ok(())
    }
    pub(crate) fn cstr(&mut self, s: &[u8]) -> Result<(), Error> {
        self.bytes(s)?;
        self.bytes(&[0])
    }
    put!(u8, u8);
    put!(i16, i16);
    put!(u16, u16);
    put!(i32, i32);
    put!(u32, u32);
    put!(u64, u64);
    put!(f32, f32);
    put!(f64, f64);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_fail_cleanly_past_the_end() {
        let mut r = Reader::new(&[1, 0, 0]);
        assert_eq!(r.i32(), Err(Error::Truncated(0)));
        assert_eq!(r.u16(), Ok(1));
        assert_eq!(r.cstr(), Ok(&[][..]));
        assert_eq!(r.cstr(), Err(Error::Unterminated(3)));
    }

    #[test]
    fn count_rejects_counts_that_cannot_fit() {
        // count 3 of 4-byte elements needs 12 bytes; only 8 follow.
        let b = [3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert!(matches!(
            Reader::new(&b).count(4),
            Err(Error::Count { count: 3, at: 0 })
        ));
        assert_eq!(Reader::new(&b).count(2), Ok(3));
        let neg = (-1i32).to_le_bytes();
        assert!(Reader::new(&neg).count(0).is_err());
    }

    #[test]
    fn writer_refuses_to_overflow() {
        let mut b = [0u8; 3];
        let mut w = Writer::new(&mut b);
        assert_eq!(w.u16(0x0102), Ok(()));
        assert_eq!(w.u16(1), Err(Error::BufferTooSmall));
        assert_eq!(b, [2, 1, 0]);
    }
}

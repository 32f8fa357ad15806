//! What spfc's tests share, so each is written once:
//!
//! - [`Counting`]: a global allocator that counts the allocations this thread makes inside
//!   [`counted`], optionally split by a predicate (Clarabel's own allocations apart). The
//!   no-allocation tests of the control step, the MPC, the formation layer and the wire
//!   decoders install it with `#[global_allocator]`.
//! - [`free_port`]: a UDP port on loopback that nothing is bound to right now.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static OURS: Cell<u64> = const { Cell::new(0) };
    static SPLIT: Cell<u64> = const { Cell::new(0) };
}

/// A counting allocator over the system's. Counting is per thread (the test harness's own
/// threads allocate meanwhile) and only inside [`counted`].
pub struct Counting {
    /// Allocations for which this returns true are counted apart ([`Counts::split`]).
    split: Option<fn() -> bool>,
}

impl Counting {
    pub const fn new() -> Counting {
        Counting { split: None }
    }

    /// Count allocations made while `split()` holds apart from the rest.
    pub const fn split_by(split: fn() -> bool) -> Counting {
        Counting { split: Some(split) }
    }

    fn count(&self) {
        // `try_with`: the allocator also runs while thread-locals are torn down.
        if ON.try_with(Cell::get).unwrap_or(false) {
            let cell = if self.split.is_some_and(|f| f()) {
                &SPLIT
            } else {
                &OURS
            };
            let _ = cell.try_with(|c| c.set(c.get() + 1));
        }
    }
}

impl Default for Counting {
    fn default() -> Self {
        Counting::new()
    }
}

// SAFETY: every call is forwarded unchanged to `System`; counting touches only const-initialised
// thread-locals, which never allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        self.count();
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        self.count();
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        self.count();
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

/// Allocations counted by [`counted`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Allocations outside the split predicate (all of them without one).
    pub ours: u64,
    /// Allocations while the split predicate held.
    pub split: u64,
}

/// Start or stop counting this thread's allocations.
pub fn count_on(on: bool) {
    ON.with(|o| o.set(on));
}

/// This thread's allocations counted so far.
pub fn counts() -> Counts {
    Counts {
        ours: OURS.with(Cell::get),
        split: SPLIT.with(Cell::get),
    }
}

/// Run `f` on this thread and count its allocations (with [`Counting`] installed as the
/// global allocator; without it both counts stay 0).
pub fn counted<T>(f: impl FnOnce() -> T) -> (T, Counts) {
    let before = counts();
    count_on(true);
    let r = f();
    count_on(false);
    let after = counts();
    let delta = Counts {
        ours: after.ours - before.ours,
        split: after.split - before.split,
    };
    (r, delta)
}

/// A UDP port on 127.0.0.1 free right now (the OS's choice; it may be taken again later).
pub fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("bind a loopback UDP socket")
}

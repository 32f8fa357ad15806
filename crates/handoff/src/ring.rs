//! A bounded single-producer single-consumer ring of `Copy` records, shareable by reference.
//!
//! ringbuf's SPSC ring is wait-free too; this one exists for the message sink, whose rings are
//! made once and claimed by whichever thread speaks, so neither end can be an owned handle.
//! The claim protocol ([`Ring::claim`], [`Ring::release`]) keeps one producer at a time; the
//! consumer is the sink's one writer thread.

use std::cell::UnsafeCell;
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

pub struct Ring<T: Copy> {
    slots: Box<[UnsafeCell<MaybeUninit<T>>]>,
    /// Next slot to read (written by the consumer only).
    head: AtomicUsize,
    /// Next slot to write (written by the producer only).
    tail: AtomicUsize,
    claimed: AtomicBool,
}

// SAFETY: a slot is written only by the one producer while it lies outside [head, tail) and
// read only by the one consumer while inside; the Release store of `tail` (after the write)
// and the Acquire load before the read order the two, and likewise for `head`.
unsafe impl<T: Copy + Send> Sync for Ring<T> {}
unsafe impl<T: Copy + Send> Send for Ring<T> {}

impl<T: Copy> Ring<T> {
    /// A ring of `capacity` records (at least 1).
    pub fn new(capacity: usize) -> Ring<T> {
        let slots = (0..capacity.max(1))
            .map(|_| UnsafeCell::new(MaybeUninit::uninit()))
            .collect();
        Ring {
            slots,
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
            claimed: AtomicBool::new(false),
        }
    }

    pub fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// Become its producer; false if another thread is.
    pub fn claim(&self) -> bool {
        self.claimed
            .compare_exchange(false, true, Ordering::AcqRel, Ordering::Relaxed)
            .is_ok()
    }

    /// Stop being its producer (what was pushed stays for the consumer).
    pub fn release(&self) {
        self.claimed.store(false, Ordering::Release);
    }

    /// Room for `n` more records now.
    pub fn room(&self) -> usize {
        let head = self.head.load(Ordering::Acquire);
        let tail = self.tail.load(Ordering::Relaxed);
        self.capacity() - tail.wrapping_sub(head)
    }

    /// Write `items` and publish them together, or none when they do not all fit.
    ///
    /// # Safety
    /// Only one thread may push at a time (the producer: the ring's claimant, or the owner
    /// when it is not shared).
    pub unsafe fn push_all(&self, items: &[T]) -> bool {
        if items.len() > self.room() {
            return false;
        }
        let tail = self.tail.load(Ordering::Relaxed);
        for (i, it) in items.iter().enumerate() {
            let slot = &self.slots[(tail.wrapping_add(i)) % self.capacity()];
            // SAFETY: outside [head, tail): the consumer does not read it (see `Sync`).
            unsafe { (*slot.get()).write(*it) };
        }
        self.tail
            .store(tail.wrapping_add(items.len()), Ordering::Release);
        true
    }

    /// Push one record; false when full.
    ///
    /// # Safety
    /// As [`Ring::push_all`].
    pub unsafe fn push(&self, item: T) -> bool {
        // SAFETY: the caller's promise, passed on.
        unsafe { self.push_all(std::slice::from_ref(&item)) }
    }

    /// Take the oldest record.
    ///
    /// # Safety
    /// Only one thread may pop at a time (the consumer).
    pub unsafe fn pop(&self) -> Option<T> {
        let head = self.head.load(Ordering::Relaxed);
        let tail = self.tail.load(Ordering::Acquire);
        if head == tail {
            return None;
        }
        let slot = &self.slots[head % self.capacity()];
        // SAFETY: inside [head, tail): written and published by the producer.
        let v = unsafe { (*slot.get()).assume_init() };
        self.head.store(head.wrapping_add(1), Ordering::Release);
        Some(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_come_out_in_order_and_a_full_ring_refuses_the_whole_batch() {
        let r = Ring::<u32>::new(4);
        unsafe {
            assert!(r.push_all(&[1, 2, 3]));
            assert!(!r.push_all(&[4, 5]), "only one slot left");
            assert!(r.push(4));
            assert!(!r.push(5));
            assert_eq!(r.pop(), Some(1));
            assert!(r.push(5));
            assert_eq!(
                std::iter::from_fn(|| r.pop()).collect::<Vec<_>>(),
                vec![2, 3, 4, 5]
            );
            assert_eq!(r.pop(), None);
        }
        assert!(r.claim());
        assert!(!r.claim());
        r.release();
        assert!(r.claim());
    }

    #[test]
    fn a_producer_and_a_consumer_thread_lose_nothing() {
        let r = std::sync::Arc::new(Ring::<u64>::new(16));
        let p = {
            let r = r.clone();
            std::thread::spawn(move || {
                for i in 0..100_000u64 {
                    while !unsafe { r.push(i) } {
                        std::hint::spin_loop();
                    }
                }
            })
        };
        let mut next = 0u64;
        while next < 100_000 {
            if let Some(v) = unsafe { r.pop() } {
                assert_eq!(v, next);
                next += 1;
            }
        }
        p.join().unwrap();
    }
}

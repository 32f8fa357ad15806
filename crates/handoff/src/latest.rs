//! A latest-value slot with a wake-up, closed when the sender goes: the control loop's
//! commands to the serial thread. Only the newest value matters (a command superseded before
//! the serial thread took it is stale), so a triple buffer carries it: both sides finish in a
//! few atomic operations of their own, whatever the other is doing.

use crate::Event;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

struct Shared {
    event: Event,
    closed: AtomicBool,
}

/// The sending side; dropping it (a normal end or a panic unwinding the thread) closes the slot.
pub struct LatestTx<T: Send> {
    input: triple_buffer::Input<T>,
    shared: Arc<Shared>,
}

/// The receiving side.
pub struct LatestRx<T: Send> {
    output: triple_buffer::Output<T>,
    shared: Arc<Shared>,
}

/// What [`LatestRx::recv_timeout`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recv<T> {
    /// The newest value sent since the last one taken.
    Value(T),
    Timeout,
    /// The sender is gone and its last value was taken.
    Closed,
}

/// Alias for the pair, for struct fields.
pub type Latest<T> = (LatestTx<T>, LatestRx<T>);

/// A slot holding `initial` (never delivered: only sent values are).
pub fn latest<T: Clone + Send>(initial: &T) -> Latest<T> {
    let (input, output) = triple_buffer::triple_buffer(initial);
    let shared = Arc::new(Shared {
        event: Event::new(),
        closed: AtomicBool::new(false),
    });
    (
        LatestTx {
            input,
            shared: shared.clone(),
        },
        LatestRx { output, shared },
    )
}

impl<T: Clone + Send> LatestTx<T> {
    /// Publish `v`; false when the value before it was never taken (superseded).
    pub fn send(&mut self, v: T) -> bool {
        let taken = self.input.consumed();
        self.input.write(v);
        self.shared.event.notify();
        taken
    }
}

impl<T: Send> Drop for LatestTx<T> {
    fn drop(&mut self) {
        self.shared.closed.store(true, Ordering::SeqCst);
        self.shared.event.notify();
    }
}

impl<T: Clone + Send> LatestRx<T> {
    /// The newest value not taken yet, waiting at most `timeout` for one.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Recv<T> {
        let deadline = Instant::now() + timeout;
        loop {
            let seen = self.shared.event.seen();
            if self.output.update() {
                return Recv::Value(self.output.output_buffer().clone());
            }
            if self.shared.closed.load(Ordering::SeqCst) {
                // The sender may have written its last value just before closing.
                if self.output.update() {
                    return Recv::Value(self.output.output_buffer().clone());
                }
                return Recv::Closed;
            }
            let now = Instant::now();
            if now >= deadline {
                return Recv::Timeout;
            }
            self.shared.event.wait_past(seen, deadline - now);
        }
    }

    /// The newest value not taken yet, without waiting.
    pub fn try_recv(&mut self) -> Recv<T> {
        self.recv_timeout(Duration::ZERO)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_newest_value_is_delivered_once_then_the_close() {
        let (mut tx, mut rx) = latest(&0u32);
        assert_eq!(rx.try_recv(), Recv::Timeout);
        assert!(tx.send(1));
        assert!(!tx.send(2), "1 was superseded before it was taken");
        assert_eq!(rx.try_recv(), Recv::Value(2));
        assert_eq!(rx.try_recv(), Recv::Timeout);
        assert!(tx.send(3));
        drop(tx);
        assert_eq!(rx.recv_timeout(Duration::from_secs(1)), Recv::Value(3));
        assert_eq!(rx.recv_timeout(Duration::from_secs(1)), Recv::Closed);
    }

    #[test]
    fn a_waiting_receiver_wakes_at_the_send() {
        let (mut tx, mut rx) = latest(&0u64);
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(30));
            tx.send(7);
            std::thread::sleep(Duration::from_millis(30));
        });
        let t0 = Instant::now();
        assert_eq!(rx.recv_timeout(Duration::from_secs(5)), Recv::Value(7));
        assert!(t0.elapsed() < Duration::from_secs(2));
        assert_eq!(rx.recv_timeout(Duration::from_secs(5)), Recv::Closed);
        t.join().unwrap();
    }
}

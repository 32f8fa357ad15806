//! The freeze test: one side of each hand-off is frozen at an arbitrary instruction, again and
//! again, and the other side's operation must still return at once. A crossbeam bounded
//! channel, the kind of hand-off this replaced, is the canary: the test must catch it spinning,
//! or it proves nothing.

use spfc_handoff::freeze::{Verdict, trials};
use spfc_handoff::{Event, Ring, latest};
use std::time::Duration;

/// A hand-off must never spin: an operation this long while its peer is frozen is stuck.
const LIMIT: Duration = Duration::from_millis(40);
const FREEZES: u64 = 4000;

/// A command-sized and a plan-sized payload (the operator's plans are ~1 KiB).
type Cmd = [u64; 5];
type Plan = [u8; 1024];

fn assert_never_spins(what: &str, v: Verdict) {
    eprintln!("{what}: {v:?}");
    assert!(
        v.freezes >= FREEZES / 2,
        "{what}: too few freezes landed: {v:?}"
    );
    assert_eq!(v.spun, 0, "{what} spun on its frozen peer: {v:?}");
}

#[test]
fn canary_a_crossbeam_bounded_channel_is_caught_spinning() {
    let (tx, rx) = crossbeam_channel::bounded::<[u8; 16384]>(2);
    let v = trials(
        40_000,
        2,
        LIMIT,
        || {
            let _ = tx.try_send([1; 16384]);
        },
        || {
            let _ = std::hint::black_box(rx.try_recv());
        },
    );
    eprintln!("crossbeam bounded, frozen sender: {v:?}");
    assert!(
        v.spun >= 1,
        "the freeze test did not catch the channel known to spin: {v:?}"
    );
}

#[test]
fn event_notify_returns_while_the_waiter_is_frozen() {
    let e = Event::new();
    let v = trials(
        FREEZES,
        1,
        LIMIT,
        || {
            e.wait_past(e.seen(), Duration::from_micros(50));
        },
        || e.notify(),
    );
    assert_never_spins("event notify (mocap), waiter (control) frozen", v);
}

#[test]
fn latest_receive_returns_while_the_sender_is_frozen() {
    let (mut tx, mut rx) = latest::<Cmd>(&[0; 5]);
    let mut i = 0u64;
    let v = trials(
        FREEZES,
        1,
        LIMIT,
        move || {
            i += 1;
            tx.send([i; 5]);
        },
        || {
            let _ = std::hint::black_box(rx.try_recv());
        },
    );
    assert_never_spins("command slot receive (serial), sender (control) frozen", v);
}

#[test]
fn latest_send_returns_while_the_receiver_is_frozen() {
    let (mut tx, mut rx) = latest::<Cmd>(&[0; 5]);
    let mut i = 0u64;
    let v = trials(
        FREEZES,
        1,
        LIMIT,
        move || {
            let _ = std::hint::black_box(rx.recv_timeout(Duration::from_micros(20)));
        },
        || {
            i += 1;
            tx.send([i; 5]);
        },
    );
    assert_never_spins(
        "latest-value send (mocap pose), receiver (control) frozen",
        v,
    );
}

#[test]
fn ring_pop_returns_while_the_producer_is_frozen_and_push_while_the_consumer_is() {
    let r = Ring::<Plan>::new(8);
    // SAFETY (both trials): one thread pushes, the other pops.
    let v = trials(
        FREEZES,
        1,
        LIMIT,
        || unsafe {
            r.push([7; 1024]);
        },
        || unsafe {
            let _ = std::hint::black_box(r.pop());
        },
    );
    assert_never_spins("ring pop, producer frozen", v);
    let r = Ring::<Plan>::new(8);
    let v = trials(
        FREEZES,
        1,
        LIMIT,
        || unsafe {
            let _ = std::hint::black_box(r.pop());
        },
        || unsafe {
            r.push([7; 1024]);
        },
    );
    assert_never_spins(
        "ring push (a real-time thread's message), consumer frozen",
        v,
    );
}

#[test]
fn ringbuf_spsc_pop_returns_while_the_producer_is_frozen() {
    use ringbuf::traits::{Consumer, Producer, Split};
    let (mut p, mut c) = ringbuf::HeapRb::<Plan>::new(8).split();
    let v = trials(
        FREEZES,
        1,
        LIMIT,
        move || {
            let _ = p.try_push([3; 1024]);
        },
        || {
            let _ = std::hint::black_box(c.try_pop());
        },
    );
    assert_never_spins("ringbuf pop (control, operator queue), producer frozen", v);
}

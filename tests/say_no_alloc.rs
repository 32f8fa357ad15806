//! `say!` from a real-time thread allocates nothing once the sink exists and the thread has
//! spoken once (its ring claimed): the line is formatted on the caller's stack.

use spfc_test_support::{Counting, counted};

#[global_allocator]
static A: Counting = Counting::new();

#[test]
fn say_allocates_nothing_after_a_threads_first_line() {
    spfc_logs::say::init();
    let t = std::thread::spawn(|| {
        spfc_logs::say!("warm-up: this thread claims its ring");
        // What the real-time threads say: numbers, names, their own error kinds. (An
        // io::Error's Display of an OS error allocates the OS's text itself, in std.)
        let err = std::io::ErrorKind::TimedOut;
        let (_, c) = counted(|| {
            for i in 0..20 {
                spfc_logs::say!(
                    "agent1: robot: drive: {err} (step {i}, v = {:.3} m/s)",
                    0.25
                );
            }
        });
        c
    });
    let c = t.join().unwrap();
    spfc_logs::say::flush(std::time::Duration::from_secs(2));
    assert_eq!(c.ours, 0, "allocations in say!: {c:?}");
}

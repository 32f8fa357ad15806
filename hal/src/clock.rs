//! Wall and monotonic clocks as integer nanoseconds, as the wire formats carry them.

/// Nanoseconds on CLOCK_MONOTONIC: comparable between processes on one host (one-way latency
/// in the emulated lab and network namespaces), meaningless across hosts.
pub fn mono_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Nanoseconds since the UNIX epoch (wall clock): what the wire formats stamp.
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

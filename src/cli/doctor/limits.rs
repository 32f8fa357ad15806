//! Real-time limits (SCHED_FIFO priority, memory locking) and the CPU governor.

use super::Check;

pub(super) use spfc_hal::rt::{fifo_allowed, has_capability, rlimit, show_limit};

pub(super) fn realtime(priority: Option<u8>) -> Check {
    const C: &str = "real-time priority";
    let (soft, hard) = rlimit(libc::RLIMIT_RTPRIO);
    let limits = format!("RLIMIT_RTPRIO {}/{}", show_limit(soft), show_limit(hard));
    let Some(p) = priority else {
        return Check::ok(
            C,
            format!(
                "[threads] priority = \"none\": the executive runs at normal priority on purpose \
                 ({limits}); remove the line for SCHED_FIFO (default {})",
                spfc_hal::rt::DEFAULT_PRIORITY
            ),
        );
    };
    match fifo_allowed(p) {
        Ok(()) => {
            let how = if soft >= p as u64 {
                ""
            } else {
                ", CAP_SYS_NICE"
            };
            Check::ok(C, format!("SCHED_FIFO {p} allowed ({limits}{how})"))
        }
        Err(e) => {
            let lower = if soft > 0 && soft != libc::RLIM_INFINITY {
                format!("lower [threads] priority to ≤ {soft}")
            } else {
                "set [threads] priority = \"none\" (normal scheduling)".into()
            };
            Check::fail(
                C,
                format!("SCHED_FIFO {p} refused: {e} ({limits})"),
                format!(
                    "run under spfc@.service (LimitRTPRIO=90), or for a shell add \
                     /etc/security/limits.d/spfc.conf (scripts/install.sh does) and log in \
                     again; or {lower}"
                ),
            )
        }
    }
}

pub(super) fn memlock(mlockall: bool) -> Check {
    const C: &str = "memory lock";
    const CAP_IPC_LOCK: u32 = 14;
    let (soft, _) = rlimit(libc::RLIMIT_MEMLOCK);
    let limit = format!("RLIMIT_MEMLOCK {}", show_limit(soft));
    if !mlockall {
        return Check::ok(C, format!("[threads] mlockall off ({limit})"));
    }
    // MCL_FUTURE under a finite limit makes later allocations fail; the executive needs all.
    if soft == libc::RLIM_INFINITY || has_capability(CAP_IPC_LOCK) {
        Check::ok(
            C,
            format!(
                "mlockall allowed ({limit}{})",
                if soft == libc::RLIM_INFINITY {
                    ""
                } else {
                    ", CAP_IPC_LOCK"
                }
            ),
        )
    } else {
        Check::fail(
            C,
            format!("mlockall needs an unlimited memlock limit ({limit})"),
            "run under spfc@.service (LimitMEMLOCK=infinity) or add the limits.d file \
             (scripts/install.sh), or set [threads] mlockall = false (it is on by default)",
        )
    }
}

pub(super) fn cpu_governor() -> Check {
    const C: &str = "cpu governor";
    let mut govs = std::collections::BTreeSet::new();
    if let Ok(rd) = std::fs::read_dir("/sys/devices/system/cpu") {
        for e in rd.flatten() {
            let p = e.path().join("cpufreq/scaling_governor");
            if let Ok(g) = std::fs::read_to_string(p) {
                govs.insert(g.trim().to_string());
            }
        }
    }
    if govs.is_empty() {
        return Check::ok(C, "no cpufreq scaling (fixed clock or a VM)");
    }
    let list = govs.iter().cloned().collect::<Vec<_>>().join(", ");
    if govs.iter().all(|g| g == "performance") {
        Check::ok(C, list)
    } else {
        Check::fail(
            C,
            format!(
                "{list} (a CPU ramping up its clock can delay the first control steps after idle)"
            ),
            "echo performance | sudo tee /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor \
             (keep it: cpufrequtils GOVERNOR=performance)",
        )
    }
}

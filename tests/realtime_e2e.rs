//! Real time by default, end to end: `spfc run` on the emulated lab asks for
//! SCHED_FIFO per thread role and locks its memory; the kernel's view of its threads
//! (/proc/PID/task) agrees with what summary.json says; without the privilege (RLIMIT_RTPRIO 0,
//! CAP_SYS_NICE and CAP_IPC_LOCK dropped, as the doctor tests do) it still drives and says so
//! in one warning; `priority = "none"` opts out without a word. Functional, not timed.

mod common;

use common::*;
use serde_json::Value;
use spfc_hal::rt::{ThreadSched, thread_scheds};
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::Duration;

const PATH: &str = "[path]\nfrom = [0.0, 0.0, 0.0]\nto = [6.0, 0.0, 0.0]\nradius = 0.5\n";

struct Ran {
    summary: Value,
    stderr: String,
    /// The executive's threads as the kernel scheduled them 2 s into the run.
    threads: Vec<ThreadSched>,
    /// The robot was commanded and moved (emulator ground truth).
    drove: bool,
}

/// `spfc run --duration 4` with `threads` as the agent file's `[threads]` section and `pre`
/// run in the child before exec.
fn run(name: &str, threads: &str, pre: Option<fn() -> std::io::Result<()>>) -> Ran {
    let lab = Lab::start(name, &["0,0,0"], &[]);
    let cfg = lab.agent_file(1, PATH, threads);
    let err = lab.dir.join("stderr.txt");
    let mut cmd = Command::new(SPFC);
    cmd.args(["run", "--config", cfg.to_str().unwrap(), "--duration", "4"])
        .stderr(std::fs::File::create(&err).unwrap())
        .stdout(Stdio::null());
    if let Some(f) = pre {
        // SAFETY: `f` only makes async-signal-safe system calls (setrlimit, prctl).
        unsafe { cmd.pre_exec(f) };
    }
    let mut child = cmd.spawn().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let threads = thread_scheds(child.id());
    let st = wait_bounded(&mut child, Duration::from_secs(20), "spfc run");
    assert!(
        st.success(),
        "{st:?}: {}",
        std::fs::read_to_string(&err).unwrap()
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(lab.dir.join("logs1/summary.json")).unwrap())
            .unwrap();
    let drove = lab
        .truth()
        .iter()
        .any(|r| r.v > 0.05 && r.cmd[0] > 0.0 && r.mode == 2);
    Ran {
        summary,
        stderr: std::fs::read_to_string(&err).unwrap(),
        threads,
        drove,
    }
}

fn thread<'a>(threads: &'a [ThreadSched], name: &str) -> &'a ThreadSched {
    threads
        .iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("no thread {name} in {threads:?}"))
}

fn fifo_of(threads: &[ThreadSched], name: &str) -> Option<u8> {
    thread(threads, name).fifo
}

/// The CPUs this test process may use, as the kernel lists them ("0-1").
fn my_cpus() -> String {
    spfc_hal::rt::cpus_allowed_list(&std::fs::read_to_string("/proc/self/status").unwrap())
}

/// summary.json's entry for one thread.
fn reported<'a>(s: &'a Value, name: &str) -> &'a Value {
    s["realtime"]["threads"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["thread"] == name)
        .unwrap_or_else(|| panic!("no {name} in {}", s["realtime"]))
}

const RT_THREADS: [&str; 3] = ["spfc-serial", "spfc-mocap", "spfc-control"];

#[test]
fn default_config_runs_each_thread_at_its_role_priority() {
    let r = run("rt-default", "", None);
    assert!(r.drove, "{}", r.stderr);
    // What summary.json says is what the kernel ran, thread by thread.
    for name in RT_THREADS {
        let kernel = fifo_of(&r.threads, name);
        assert_eq!(
            reported(&r.summary, name)["priority"].as_u64(),
            kernel.map(u64::from),
            "{name}: {}",
            r.summary["realtime"]
        );
    }
    // Not real time: the monitor and the logger.
    assert_eq!(fifo_of(&r.threads, "spfc-latency"), None);
    assert_eq!(fifo_of(&r.threads, "spfc-log"), None);
    if !is_root() {
        eprintln!("SKIPPED (the priority layout): not root, SCHED_FIFO may be refused here");
        return;
    }
    // serial 80 > mocap 79 > control 78 (rt::Role), memory locked, one report, no warning.
    assert_eq!(fifo_of(&r.threads, "spfc-serial"), Some(80));
    assert_eq!(fifo_of(&r.threads, "spfc-mocap"), Some(79));
    assert_eq!(fifo_of(&r.threads, "spfc-control"), Some(78));
    // One CPU for the chain by default ([threads] cpu = "auto"); the others stay free.
    let last = spfc_hal::rt::auto_cpu().unwrap();
    for name in RT_THREADS {
        assert_eq!(thread(&r.threads, name).cpus, last.to_string(), "{name}");
    }
    assert_eq!(thread(&r.threads, "spfc-log").cpus, my_cpus());
    assert_eq!(r.summary["realtime"]["granted"], true, "{}", r.summary);
    assert_eq!(r.summary["realtime"]["mlockall"]["locked"], true);
    assert!(!r.stderr.contains("warning: real time"), "{}", r.stderr);
}

#[test]
fn without_the_privilege_it_still_drives_and_says_so_once() {
    let r = run("rt-refused", "", Some(no_realtime_limits));
    assert!(r.drove, "{}", r.stderr);
    for name in RT_THREADS {
        assert_eq!(fifo_of(&r.threads, name), None, "{name}");
        // Not pinned either: a normal-priority thread must be free to leave a busy CPU.
        assert_eq!(thread(&r.threads, name).cpus, my_cpus(), "{name}");
        let t = reported(&r.summary, name);
        assert_eq!(t["policy"], "SCHED_OTHER", "{t}");
        assert!(t["asked"].as_u64().is_some(), "{t}");
        assert!(
            t["error"]
                .as_str()
                .is_some_and(|e| e.contains("Operation not permitted")),
            "{t}"
        );
    }
    assert_eq!(r.summary["realtime"]["granted"], false);
    let m = &r.summary["realtime"]["mlockall"];
    assert_eq!(m["locked"], false, "{m}");
    assert!(
        m["error"]
            .as_str()
            .unwrap()
            .contains("RLIMIT_MEMLOCK 65536"),
        "{m}"
    );
    // One warning, naming every refusal and the fix.
    let warnings: Vec<&str> = r
        .stderr
        .lines()
        .filter(|l| l.contains("warning: real time"))
        .collect();
    assert_eq!(warnings.len(), 1, "{}", r.stderr);
    for part in [
        "spfc-serial (SCHED_FIFO 80",
        "spfc-control (SCHED_FIFO 78",
        "RLIMIT_RTPRIO 0/0",
        "memory not locked",
        "LimitRTPRIO=90",
        "spfc doctor",
        "priority = \"none\"",
    ] {
        assert!(
            warnings[0].contains(part),
            "{part:?} not in {}",
            warnings[0]
        );
    }
}

#[test]
fn priority_none_opts_out_without_a_warning() {
    let r = run(
        "rt-none",
        "[threads]\npriority = \"none\"\nmlockall = false\n",
        None,
    );
    assert!(r.drove, "{}", r.stderr);
    for name in RT_THREADS {
        assert_eq!(fifo_of(&r.threads, name), None, "{name}");
        assert_eq!(thread(&r.threads, name).cpus, my_cpus(), "{name}");
        let t = reported(&r.summary, name);
        assert_eq!(t["asked"], Value::Null, "{t}");
        assert_eq!(t["error"], Value::Null, "{t}");
    }
    assert_eq!(r.summary["realtime"]["mlockall"]["asked"], false);
    assert!(!r.stderr.contains("warning: real time"), "{}", r.stderr);
}

/// `cpu = "none"` (as root, SCHED_FIFO granted): the chain threads run free, on any allowed
/// CPU, and the report gives no CPU.
#[test]
fn cpu_none_leaves_the_chain_free() {
    if !is_root() {
        eprintln!("SKIPPED: not root, SCHED_FIFO may be refused here");
        return;
    }
    let r = run("rt-free", "[threads]\ncpu = \"none\"\n", None);
    assert!(r.drove, "{}", r.stderr);
    for name in RT_THREADS {
        assert_eq!(thread(&r.threads, name).cpus, my_cpus(), "{name}");
        assert_eq!(reported(&r.summary, name)["cpu"], Value::Null, "{name}");
    }
    assert_eq!(fifo_of(&r.threads, "spfc-control"), Some(78));
}

//! Watching a running demo: progress on stderr, the scenario's scripted kills and operator
//! commands, every process's health, until every agent is stopped at the end, the duration
//! runs out, something dies, or Ctrl-C; then the verdict on whether the run happened.

use super::launch::Launched;
use super::{DemoOptions, collect, log_tail, operator, realtime, soak};
use crate::scenario::Scenario;
use std::io::{IsTerminal, Write};
use std::path::Path;
use std::process::ExitStatus;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What the watch saw.
pub struct Watch {
    /// Agents that exited on their own (not killed by the scenario), with their status.
    pub died: Vec<(u32, ExitStatus)>,
    pub emu_died: bool,
    /// Per member: seen driving at least once (a formation that never starts is no run).
    pub ever_drove: Vec<bool>,
    /// Agents the scenario SIGKILLed.
    pub killed: Vec<u32>,
    pub rt_snapshot: Option<realtime::Snapshot>,
    pub replay_report: serde_json::Value,
    pub monitor: soak::Monitor,
    pub operator: operator::Script,
    /// `--hold`: the lab stays up until Ctrl-C.
    pub hold: bool,
    /// Every agent stood at the end of its path when last looked at before Ctrl-C.
    pub parked: bool,
}

/// The telemetry statuses that mean a robot is driving.
const DRIVING: [&str; 3] = ["tracking", "fallback", "aligning"];

/// Watch the lab `l` until the run is over (see the module documentation).
pub fn watch(
    s: &Scenario,
    o: &DemoOptions,
    out: &Path,
    l: &mut Launched,
    stop: &AtomicBool,
) -> Result<Watch, String> {
    let n = s.formation.members().len();
    let tty = std::io::stderr().is_terminal() && !o.quiet;
    let mut last_print = Instant::now();
    let logs: Vec<_> = s
        .formation
        .members()
        .iter()
        .map(|m| out.join(format!("agent{}.log", m.id)))
        .collect();
    // Until the start is seen, the run may wait for forming's timeout past the planned start.
    let forming_s = spfc_core::control::forming::FormingSettings::default().timeout + 2.0;
    let mut trackers: Vec<spfc_core::spatial::Tracker> = (0..n)
        .map(|_| spfc_core::spatial::Tracker::new(Default::default()))
        .collect();
    let names: Vec<(String, u32)> = std::iter::once("lab-emu".to_string())
        .chain(
            s.formation
                .members()
                .iter()
                .map(|m| format!("agent{}", m.id)),
        )
        .zip(l.procs.0.iter().map(|c| c.id()))
        .collect();
    let mut w = Watch {
        died: Vec::new(),
        emu_died: false,
        ever_drove: vec![false; n],
        killed: Vec::new(),
        rt_snapshot: None,
        replay_report: serde_json::Value::Null,
        monitor: soak::Monitor::create(out, l.emu_t0).map_err(|e| format!("soak.csv: {e}"))?,
        operator: operator::Script::new(s, out)?,
        hold: o.hold,
        parked: false,
    };
    loop {
        // Faster until the start is known: the emulator's faults count from its announcement.
        std::thread::sleep(Duration::from_millis(if l.started() { 250 } else { 50 }));
        // Read before the statuses: after Ctrl-C the agents write their shutdown, which says
        // nothing about where the session ended.
        let stopping = stop.load(Ordering::Relaxed);
        w.monitor.tick(&names);
        let t_emu = l.emu_t0.elapsed().as_secs_f64();
        // The scripted kills and commands count from the start the agents report.
        if l.note_start(&logs) {
            w.operator.tick(t_emu - l.start_emu_s(), l.emu_t0);
            w.kill_scripted(s, l, t_emu);
        }
        let deadline = l.emu_t0
            + Duration::from_secs_f64(match l.started() {
                true => l.start_emu_s() + s.duration,
                false => l.planned_start_emu_s + forming_s + s.duration,
            });
        let statuses: Vec<Option<String>> = s
            .formation
            .members()
            .iter()
            .map(|m| collect::last_status(&out.join(format!("agent{}/telemetry.csv", m.id))))
            .collect();
        let is =
            |st: &Option<String>, names: &[&str]| st.as_deref().is_some_and(|x| names.contains(&x));
        for (seen, st) in w.ever_drove.iter_mut().zip(&statuses) {
            *seen |= is(st, &DRIVING) || is(st, &["end_of_path"]);
        }
        // Once everyone drives, every thread has set itself up: what the kernel runs them at.
        if w.rt_snapshot.is_none() && w.ever_drove.iter().all(|d| *d) {
            let agents: Vec<(u32, u32)> = s
                .formation
                .members()
                .iter()
                .zip(l.procs.0.iter().skip(1))
                .map(|(m, c)| (m.id, c.id()))
                .collect();
            w.rt_snapshot = Some(realtime::Snapshot::take(l.procs.0[0].id(), &agents));
        }
        let done = statuses
            .iter()
            .filter(|st| is(st, &["end_of_path"]))
            .count();
        let running = statuses.iter().filter(|st| is(st, &DRIVING)).count();
        if !stopping {
            w.parked = done == n;
        }
        let alive = w.check_processes(s, o, out, l);
        if (tty && last_print.elapsed() > Duration::from_millis(500))
            || (!o.quiet && last_print.elapsed() > Duration::from_secs(10))
        {
            let t = l.emu_t0.elapsed().as_secs_f64() - l.start_emu_s();
            let err = super::progress_error(s, out, &mut trackers);
            let line = format!(
                "{} t={t:6.1}s  agents running {running}/{n}, at the end {done}/{n}, processes {alive}/{n}  formation error {}",
                s.name,
                err.map_or("-".into(), |e| format!("{:.1} cm", e * 100.0))
            );
            if tty {
                eprint!("\r{line}   ");
            } else {
                eprintln!("{line}");
            }
            let _ = std::io::stderr().flush();
            last_print = Instant::now();
        }
        if done == n
            && let Some(rec) = &l.recorder
        {
            w.replay_report = super::replay_phase(
                rec,
                s,
                out,
                &l.agent_files,
                &mut l.procs,
                l.emu_t0,
                &l.addrs,
            )?;
            break;
        }
        // --hold: the lab stays up after the path, the deadline and an agent's exit.
        let over = done == n
            || !w.died.is_empty()
            || alive < n - w.killed.len()
            || Instant::now() > deadline;
        if (over && !o.hold) || w.emu_died || stop.load(Ordering::Relaxed) {
            break;
        }
    }
    if tty {
        eprintln!();
    }
    Ok(w)
}

impl Watch {
    /// The scenario's SIGKILLs that are due: a netbook that dies without a word.
    fn kill_scripted(&mut self, s: &Scenario, l: &mut Launched, t_emu: f64) {
        for f in s.faults.iter().filter(|f| f.kind == "kill") {
            if t_emu >= l.start_emu_s() + f.from
                && !self.killed.contains(&f.agent)
                && let Some(i) = s.formation.index_of(f.agent)
            {
                let _ = l.procs.0[1 + i].kill();
                self.killed.push(f.agent);
                eprintln!(
                    "spfc demo: t={:.1}s SIGKILL to agent {}",
                    t_emu - l.start_emu_s(),
                    f.agent
                );
            }
        }
    }

    /// Note every process that exited; returns how many agents are alive.
    fn check_processes(
        &mut self,
        s: &Scenario,
        o: &DemoOptions,
        out: &Path,
        l: &mut Launched,
    ) -> usize {
        let mut alive = 0;
        for (i, c) in l.procs.0.iter_mut().skip(1).enumerate() {
            match c.try_wait() {
                Ok(None) => alive += 1,
                Ok(Some(st)) => {
                    let id = s.formation.members()[i].id;
                    if !self.killed.contains(&id) && !self.died.iter().any(|(d, _)| *d == id) {
                        self.died.push((id, st));
                        if o.hold {
                            // The lab stays up: the operator may restart the agent.
                            eprintln!(
                                "spfc demo: agent {id} exited ({st}); --hold keeps the lab: \
                                 restart it with `spfc run --config {}` in {}",
                                l.agent_files[i].display(),
                                out.display()
                            );
                        }
                    }
                }
                Err(_) => {}
            }
        }
        if !self.emu_died && l.procs.0[0].try_wait().ok().flatten().is_some() {
            self.emu_died = true;
        }
        alive
    }

    /// Why the run did not happen as planned (empty: it did), each reason with its evidence
    /// printed first.
    pub fn incomplete(
        &self,
        s: &Scenario,
        out: &Path,
        emu_log: &Path,
        interrupted: bool,
    ) -> Vec<String> {
        let mut incomplete = Vec::new();
        // On Ctrl-C the terminal signals the agents too: their clean exits are not news.
        for (id, st) in self
            .died
            .iter()
            .filter(|(_, st)| !(interrupted && st.success()))
        {
            let log = out.join(format!("agent{id}.log"));
            incomplete.push(format!("agent {id} exited ({st}) before the end"));
            eprintln!(
                "spfc demo: agent {id} exited ({st}); the last lines of {}:\n{}",
                log.display(),
                log_tail(&log, 8)
            );
        }
        if self.emu_died {
            incomplete.push("lab-emu exited before the end".to_string());
            eprintln!(
                "spfc demo: lab-emu exited; the last lines of {}:\n{}",
                emu_log.display(),
                log_tail(emu_log, 8)
            );
        }
        if cut_short(interrupted, self.hold, self.parked) {
            incomplete.push("interrupted (SIGINT/SIGTERM) before the end".to_string());
        }
        for (m, drove) in s.formation.members().iter().zip(&self.ever_drove) {
            if *drove || self.killed.contains(&m.id) || self.died.iter().any(|(d, _)| *d == m.id) {
                continue;
            }
            let log = out.join(format!("agent{}.log", m.id));
            incomplete.push(format!("agent {} never started driving", m.id));
            if !interrupted {
                eprintln!(
                    "spfc demo: agent {} never started driving; the last lines of {}:\n{}",
                    m.id,
                    log.display(),
                    log_tail(&log, 8)
                );
            }
        }
        incomplete
    }
}

/// Whether a SIGINT/SIGTERM (`interrupted`) cut the run short. With `--hold` (`hold`) Ctrl-C is
/// how a session ends: a whole one when every robot stood at the end of its path (`parked`:
/// the scenario's, or the operator's last goal); mid-path it is cut short, as without `--hold`.
fn cut_short(interrupted: bool, hold: bool, parked: bool) -> bool {
    interrupted && !(hold && parked)
}

#[cfg(test)]
mod tests {
    #[test]
    fn ctrl_c_ends_a_held_session_at_the_end_of_a_path_and_cuts_anything_else_short() {
        use super::cut_short;
        assert!(
            !cut_short(true, true, true),
            "--hold, parked: the session's end"
        );
        assert!(cut_short(true, true, false), "--hold, mid-path");
        assert!(
            cut_short(true, false, true),
            "no --hold: Ctrl-C is never the end"
        );
        assert!(!cut_short(false, false, false), "not interrupted");
    }
}

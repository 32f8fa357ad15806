//! The operator's scripted commands in a demo run: a `stop_all` fault sends the signed
//! stop-all at its `from` and the resume at its `to` (seconds after the start), from the
//! run's own station key, as `spfc stop` / `spfc resume` would. Each send repeats for ~1 s on a
//! thread of its own, so the demo's loop keeps watching; the emulator time of each command's
//! first copy goes to metrics.json (`operator`), for tests to time the robots against.

use crate::operator::{Station, send_command};
use crate::scenario::Scenario;
use spfc_core::formation::Formation;
use spfc_core::formation::operator::COMMAND_REPEAT_S;
use spfc_wire::command::Command;
use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

/// One scheduled command: (seconds after the start, command, sender thread once sent).
type Slot = (f64, Command, Option<JoinHandle<Result<(u64, f64), String>>>);

pub struct Script {
    slots: Vec<Slot>,
    setup: Option<Arc<(Formation, Station)>>,
}

impl Script {
    /// The commands of `s`'s `stop_all` faults, signed with the station key of the run's
    /// formation in `out`.
    pub fn new(s: &Scenario, out: &Path) -> Result<Script, String> {
        let mut slots: Vec<Slot> = Vec::new();
        for f in s.faults.iter().filter(|f| f.kind == "stop_all") {
            slots.push((f.from, Command::StopAll, None));
            slots.push((f.to, Command::Resume, None));
        }
        let setup = if slots.is_empty() {
            None
        } else {
            let f = spfc_config::read_formation(&out.join("formation.toml"))
                .map_err(|e| e.to_string())?;
            let st = Station::for_formation(&f, None)?;
            Some(Arc::new((f, st)))
        };
        Ok(Script { slots, setup })
    }

    /// Send what is due at `t` (seconds after the start); `emu_t0` is the emulator's time 0.
    pub fn tick(&mut self, t: f64, emu_t0: Instant) {
        let Some(setup) = &self.setup else {
            return;
        };
        for (at, cmd, sent) in &mut self.slots {
            if sent.is_none() && t >= *at {
                let (setup, cmd) = (setup.clone(), *cmd);
                *sent = Some(std::thread::spawn(move || {
                    let (f, st) = &*setup;
                    send_command(f, st, cmd, COMMAND_REPEAT_S)
                        .map(|(n, first)| (n, first.duration_since(emu_t0).as_secs_f64()))
                }));
            }
        }
    }

    /// What was sent, as JSON: per command its name, number and emulator time of the first
    /// copy (or the error).
    pub fn finish(&mut self) -> serde_json::Value {
        let mut v = Vec::new();
        for (at, cmd, sent) in &mut self.slots {
            let name = match cmd {
                Command::StopAll => "stop_all",
                Command::Resume => "resume",
                Command::Heartbeat => "heartbeat",
            };
            let r = sent.take().map(|h| h.join());
            v.push(match r {
                Some(Ok(Ok((n, t)))) => {
                    serde_json::json!({"command": name, "at_s": at, "number": n, "sent_emu_s": t})
                }
                Some(Ok(Err(e))) => serde_json::json!({"command": name, "at_s": at, "error": e}),
                Some(Err(_)) => serde_json::json!({"command": name, "at_s": at, "error": "panicked"}),
                None => serde_json::json!({"command": name, "at_s": at, "error": "not sent (run ended first)"}),
            });
        }
        serde_json::json!(v)
    }
}

//! The operator's side of the signed messages: the station's key and command
//! number, and sending a signed command or plan to every agent of a formation. Used by
//! `spfc stop`/`resume`/`plan --send`, the demo and the lab station.
//!
//! The station holds the formation's Ed25519 secret key (mode 0600; by default the formation's
//! `station_key` file with the extension `.key`: `station.pub` → `station.key`) and its
//! command number (the same path with `.number`), which it raises and persists before every plan or
//! command it sends. Agents hold only the public half (`station.pub`).

use spfc_config::keys;
use spfc_core::formation::Formation;
use spfc_core::formation::operator::{COMMAND_REPEAT_S, next_number};
use spfc_wire::command::{self, Command};
use spfc_wire::{KEY_LEN, StationKey};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The station's signing key and where its number lives.
pub struct Station {
    pub key: StationKey,
    number_file: PathBuf,
}

impl Station {
    /// The station key of `formation`: `explicit`, or its `station_key` file with `.key`.
    pub fn for_formation(
        formation: &Formation,
        explicit: Option<&Path>,
    ) -> Result<Station, String> {
        let file = explicit.map_or_else(
            || formation.station_key_file.with_extension("key"),
            Path::to_path_buf,
        );
        let key = keys::station_key(&file, formation.test_keys).map_err(|e| e.to_string())?;
        if key.public() != formation.operator {
            return Err(format!(
                "{} is not the station key of formation {:?}: its public half is not {}'s \
                 station_key",
                file.display(),
                formation.name,
                formation.file
            ));
        }
        Ok(Station {
            key,
            number_file: file.with_extension("number"),
        })
    }

    /// A station from its key and number file (tests, and callers that resolved both).
    pub fn new(key: StationKey, number_file: PathBuf) -> Station {
        Station { key, number_file }
    }

    /// The next command number, persisted before it is returned.
    pub fn next_number(&self) -> Result<u64, String> {
        let last = spfc_config::operator_number::load_operator_number(&self.number_file)?;
        let n = next_number(last, spfc_hal::clock::unix_ns());
        spfc_config::operator_number::store_operator_number(&self.number_file, n)
            .map_err(|e| format!("{}: {e}", self.number_file.display()))?;
        Ok(n)
    }
}

/// Sign `cmd` once and send it to every agent of `formation` every 50 ms for `repeat_s`
/// (agents act on its number once). Returns the number and the instant of the first copy.
pub fn send_command(
    formation: &Formation,
    station: &Station,
    cmd: Command,
    repeat_s: f64,
) -> Result<(u64, Instant), String> {
    let number = station.next_number()?;
    let first = send_signed(formation, cmd, Some(number), &station.key, repeat_s)?;
    Ok((number, first))
}

/// Sign a stop-all with a stop key (one of the formation's `stop_keys`, not the station's)
/// and send it as [`send_command`] does. Agents judge such a stop by its instant alone, so its
/// number is that instant and no number file is kept. Returns the instant of the first copy.
pub fn send_stop_with(
    formation: &Formation,
    stop_key: &StationKey,
    repeat_s: f64,
) -> Result<Instant, String> {
    send_signed(formation, Command::StopAll, None, stop_key, repeat_s)
}

fn send_signed(
    formation: &Formation,
    cmd: Command,
    number: Option<u64>,
    key: &StationKey,
    repeat_s: f64,
) -> Result<Instant, String> {
    let issued_unix_ns = spfc_hal::clock::unix_ns();
    let repr = command::Repr {
        command: cmd,
        number: number.unwrap_or(issued_unix_ns),
        issued_unix_ns,
    };
    let mut buf = [0u8; command::LEN];
    repr.emit(&mut buf, key).map_err(|e| e.to_string())?;
    let to: Vec<SocketAddr> = formation.members().iter().map(|m| m.address).collect();
    let sock = UdpSocket::bind("0.0.0.0:0").map_err(|e| format!("socket: {e}"))?;
    let first = Instant::now();
    let copies = (repeat_s.clamp(0.0, COMMAND_REPEAT_S) / 0.05).floor() as u32 + 1;
    // Sleep only (spin 0), a copy every 50 ms from the first.
    let mut timer = spfc_hal::rt::Periodic::new(Duration::from_millis(50), Duration::ZERO, first);
    for _ in 0..copies {
        timer.wait();
        for a in &to {
            // A lost copy is what the repeats are for; an unreachable agent is not an error.
            let _ = sock.send_to(&buf, a);
        }
    }
    Ok(first)
}

/// A stop key's secret half (`spfc keygen --stop-key NAME` writes NAME.key), checked against
/// the formation: its public half must be one of `stop_keys`.
pub fn stop_key_for(formation: &Formation, file: &Path) -> Result<StationKey, String> {
    let key = keys::station_key(file, formation.test_keys).map_err(|e| e.to_string())?;
    if !formation.stop_keys.contains(&key.public()) {
        return Err(format!(
            "{} is not a stop key of formation {:?}: its public half is not among {}'s \
             stop_keys",
            file.display(),
            formation.name,
            formation.file
        ));
    }
    Ok(key)
}

pub fn random_key() -> Result<[u8; KEY_LEN], String> {
    let mut b = [0u8; KEY_LEN];
    // SAFETY: getrandom(2) writes at most b.len() bytes into the buffer we own.
    let n = unsafe { libc::getrandom(b.as_mut_ptr().cast(), b.len(), 0) };
    if n != b.len() as isize {
        return Err(format!("getrandom: {}", std::io::Error::last_os_error()));
    }
    Ok(b)
}

/// Send `path` as one signed plan to every agent of `configs` (each resolved to its formation
/// address), five times against loss; returns (agent id, address) of each destination. The
/// station key is `station_key`, or the first agent's formation's (`station.pub` → `.key`);
/// the plan number is the station's next ([`Station::next_number`]).
pub fn send_path(
    path: &spfc_core::path::Path,
    configs: &[std::path::PathBuf],
    start_in: f64,
    station_key: Option<&std::path::Path>,
) -> Result<Vec<(u32, std::net::SocketAddr)>, String> {
    let now = spfc_hal::clock::unix_ns();
    let start = now + (start_in.max(0.0) * 1e9) as u64;
    let mut station = None;
    let mut msg = None;
    let sock = std::net::UdpSocket::bind("0.0.0.0:0").map_err(|e| format!("socket: {e}"))?;
    let mut sent = Vec::new();
    let mut datagrams = Vec::new();
    let mut buf = [0u8; spfc_wire::path_msg::MAX_LEN];
    let mut station_addr = None;
    for f in configs {
        let c = spfc_config::load(f).map_err(|e| e.to_string())?;
        let Some(form) = spfc_config::load_formation(&c, Some(path)).map_err(|e| e.to_string())?
        else {
            return Err(format!(
                "{}: no [formation]: nowhere to send the path",
                f.display()
            ));
        };
        // The agent's address in the formation table (its bind address may be a wildcard).
        let addr = form
            .member(c.agent.id)
            .map(|m| m.address)
            .ok_or_else(|| format!("{}: agent {} not in the formation", f.display(), c.agent.id))?;
        if station.is_none() {
            let st = Station::for_formation(&form, station_key)?;
            let plan = st.next_number()?;
            msg = Some(
                spfc_core::formation::path_message(path, plan, start).map_err(|e| e.to_string())?,
            );
            station = Some(st);
            // The lab station hears the plan too, to draw it.
            station_addr = form.station;
        }
        let (Some(st), Some(msg)) = (&station, &msg) else {
            return Err("no station key".into());
        };
        if st.key.public() != form.operator {
            return Err(format!(
                "{}: its formation has another station key than the first agent's",
                f.display()
            ));
        }
        let n = msg.emit(&mut buf, &st.key).map_err(|e| e.to_string())?;
        datagrams.push((c.agent.id, addr, buf[..n].to_vec()));
        sent.push((c.agent.id, addr));
    }
    // Five copies 5 ms apart: on a link losing 20 %, all five are lost with p = 3e-4. The
    // agents take the same path (same hash) once.
    for copy in 0..5 {
        if copy > 0 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        for (id, addr, d) in &datagrams {
            sock.send_to(d, addr)
                .map_err(|e| format!("send to agent {id} at {addr}: {e}"))?;
        }
        // The same datagram (one plan, one key); best effort: a station that is not running
        // must not stop the plan.
        if let (Some(to), Some((_, _, d))) = (station_addr, datagrams.first()) {
            let _ = sock.send_to(d, to);
        }
    }
    Ok(sent)
}

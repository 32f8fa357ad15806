//! `spfc base --stop`: stop the wheels and leave the OI over a port that another process may
//! still hold. The systemd unit runs it as `ExecStopPost=` whatever ended the executive.
//!
//! The driver opens its port with TIOCEXCL (the serialport crate does), so a second open by an
//! ordinary user fails with EBUSY while a hung executive still holds it; root (CAP_SYS_ADMIN)
//! may open an exclusive tty anyway, which is why the unit runs this with the `+` prefix. The
//! port is opened here with plain `open(2)` (no TIOCEXCL of our own, nothing cleared on the
//! holder's behalf), set to the model's 8N1 raw line settings, and sent, in one write, the
//! driver's own shutdown sequence (`hal::oi::driver` `shutdown`, as libcreate's `disconnect()`):
//! Drive Direct 0,0 `[145][0][0][0][0]` (C1 p.9, C2 p.14: right wheel first; Safe/Full only,
//! and in Passive/Off the motors are already off), Start `[128]` (→ Passive from any mode,
//! C1 p.7, C2 p.8), and on Create 2 Stop `[173]` (→ Off, stream ends; Create 2 only, C2 p.8).

use spfc_hal::oi::Model;
use spfc_hal::oi::holders::holders;
use std::io::Write;
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::time::{Duration, Instant};

/// The bytes `--stop` sends for `model`, in order: the driver's and the guardian's shutdown
/// sequence (`spfc_hal::oi::halt::stop_bytes`).
pub fn stop_bytes(model: Model) -> Vec<u8> {
    let (b, n) = spfc_hal::oi::halt::stop_bytes(model);
    b[..n].to_vec()
}

/// Why the stop could not be sent.
#[derive(Debug, thiserror::Error)]
pub enum StopError {
    #[error("{port}: {reason}")]
    Open { port: String, reason: String },
    #[error(
        "{port} is held exclusively by {holders}; only root can open it now (the unit's ExecStopPost runs with +)"
    )]
    Busy { port: String, holders: String },
    #[error("{port}: line settings: {reason}")]
    Termios { port: String, reason: String },
    #[error("{port}: write: {reason}")]
    Write { port: String, reason: String },
}

/// Open `port` (even if another process holds it, where this user may), set 8N1 raw at the
/// model's baud, write [`stop_bytes`] and wait up to 0.5 s for them to leave. Returns the bytes.
pub fn stop_over_port(port: &Path, model: Model) -> Result<Vec<u8>, StopError> {
    let file = open_raw(port, model)?;
    write_stop(&file, port, model)
}

/// `port` opened with plain `open(2)` (no TIOCEXCL, no lock: the driver can still open it
/// exclusively after) and set to 8N1 raw at the model's baud.
pub fn open_raw(port: &Path, model: Model) -> Result<std::fs::File, StopError> {
    let name = port.display().to_string();
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(port)
        .map_err(|e| {
            if e.raw_os_error() == Some(libc::EBUSY) {
                StopError::Busy {
                    port: name.clone(),
                    holders: describe(&holders(port)),
                }
            } else {
                StopError::Open {
                    port: name.clone(),
                    reason: e.to_string(),
                }
            }
        })?;
    let fd = file.as_raw_fd();
    // SAFETY: termios is plain old data; the calls only read/write it and the open fd.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::isatty(fd) == 1 {
            let speed = match model.baud() {
                57_600 => libc::B57600,
                _ => libc::B115200,
            };
            let r = if libc::tcgetattr(fd, &mut t) == 0 {
                libc::cfmakeraw(&mut t);
                t.c_cflag |= libc::CLOCAL | libc::CREAD;
                t.c_cflag &= !(libc::CSTOPB | libc::PARENB | libc::CRTSCTS);
                libc::cfsetspeed(&mut t, speed);
                libc::tcsetattr(fd, libc::TCSANOW, &t)
            } else {
                -1
            };
            if r != 0 {
                return Err(StopError::Termios {
                    port: name,
                    reason: std::io::Error::last_os_error().to_string(),
                });
            }
        }
    }
    Ok(file)
}

/// Write [`stop_bytes`] on `file` (the port `port`, opened by [`open_raw`]) and wait up to 0.5 s
/// for them to leave. Returns the bytes.
pub fn write_stop(file: &std::fs::File, port: &Path, model: Model) -> Result<Vec<u8>, StopError> {
    let name = port.display().to_string();
    let bytes = stop_bytes(model);
    let mut left: &[u8] = &bytes;
    let deadline = Instant::now() + Duration::from_millis(500);
    let mut f = file;
    while !left.is_empty() {
        match f.write(left) {
            Ok(n) => left = &left[n..],
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock && Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                return Err(StopError::Write {
                    port: name,
                    reason: e.to_string(),
                });
            }
        }
    }
    // 7 bytes at 57600 baud take 1.2 ms; give the UART time before close (a USB adapter
    // could otherwise drop them when its last user closes).
    std::thread::sleep(Duration::from_millis(20));
    Ok(bytes)
}

/// `Some(who)` when some process holds `port` in exclusive mode (TIOCEXCL, as the driver
/// opens it): a running agent or `spfc base`. Asked with TIOCGEXCL where this user may open
/// the port (root may even while it is exclusive); an EBUSY open says the same.
pub fn exclusive_holder(port: &Path) -> Option<String> {
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(port);
    let held = match file {
        Err(e) => e.raw_os_error() == Some(libc::EBUSY),
        Ok(f) => {
            let mut excl: libc::c_int = 0;
            // SAFETY: TIOCGEXCL writes one int (Linux ≥ 3.8).
            let r = unsafe { libc::ioctl(f.as_raw_fd(), libc::TIOCGEXCL, &mut excl) };
            r == 0 && excl != 0
        }
    };
    held.then(|| describe(&holders(port)))
}

/// "pid 123 (spfc), pid 456 (screen)", or "another process" when /proc does not say (another
/// user's processes: `sudo fuser -v PORT` names them).
pub fn describe(holders: &[(u32, String)]) -> String {
    if holders.is_empty() {
        return "another process (`sudo fuser -v PORT` names it)".into();
    }
    holders
        .iter()
        .map(|(p, c)| format!("pid {p} ({c})"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stop_bytes_are_drive_direct_zero_start_and_stop_on_create2_only() {
        // 145 with right = left = 0 (C2 p.14), 128 Start, 173 Stop (C2 p.8).
        assert_eq!(stop_bytes(Model::Create2), [145, 0, 0, 0, 0, 128, 173]);
        // Create 1 has no Stop opcode; Start alone leaves Safe/Full for Passive (C1 p.7).
        assert_eq!(stop_bytes(Model::Create1), [145, 0, 0, 0, 0, 128]);
    }
}

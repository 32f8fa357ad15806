//! Stop a robot over its port without the driver: for the guardian that outlives a killed
//! executive and for an operator's last resort. It opens the port (exclusive, so it only
//! succeeds once whoever held it is gone), writes the shutdown sequence the driver itself ends
//! with, and closes it.
//!
//! Bytes (C1 pp.7–16, C2 pp.8–22): Drive Direct 145 with both wheels 0 (`91 00 00 00 00`),
//! Start 128 (any mode → Passive, motors off), and on Create 2 Stop 173 (→ Off, stream ends).

use super::command::Command;
use super::driver::{Error, Settings};
use super::model::Model;
use std::io::Write;
use std::time::{Duration, Instant};

/// The shutdown sequence for `model`, as written on the wire.
pub fn stop_bytes(model: Model) -> ([u8; 8], usize) {
    let mut buf = [0u8; 8];
    let mut n = 0;
    let mut cmds = vec![Command::DriveDirect { right: 0, left: 0 }, Command::Start];
    if model == Model::Create2 {
        cmds.push(Command::Stop);
    }
    for c in cmds {
        n += c.emit(&mut buf[n..]).unwrap_or(0);
    }
    (buf, n)
}

/// Open `settings.port` (retrying while it is busy or absent, up to `patience`), write
/// [`stop_bytes`] and close. Returns how long it took.
pub fn halt(settings: &Settings, patience: Duration) -> Result<Duration, Error> {
    let t0 = Instant::now();
    let baud = settings.baud.unwrap_or(settings.model.baud());
    let path = settings.port.to_string_lossy().into_owned();
    let (bytes, n) = stop_bytes(settings.model);
    loop {
        let opened = serialport::new(&path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(100))
            .open();
        match opened {
            Ok(mut port) => {
                return port
                    .write_all(&bytes[..n])
                    .and_then(|_| port.flush())
                    .map(|_| t0.elapsed())
                    .map_err(|e| Error::Disconnected {
                        port: path.clone(),
                        reason: e.to_string(),
                    });
            }
            Err(e) if t0.elapsed() >= patience => {
                return Err(Error::Open {
                    port: path,
                    reason: e.to_string(),
                });
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stop_bytes_are_the_drivers_shutdown_sequence() {
        // 145 (0x91) right 0 left 0; 128 (0x80); Create 2 adds 173 (0xAD).
        let (b, n) = stop_bytes(Model::Create2);
        assert_eq!(&b[..n], &[0x91, 0, 0, 0, 0, 0x80, 0xAD]);
        let (b, n) = stop_bytes(Model::Create1);
        assert_eq!(&b[..n], &[0x91, 0, 0, 0, 0, 0x80]);
    }

    #[test]
    fn a_missing_port_is_an_error_after_the_patience() {
        let s = Settings::new("/nonexistent/spfc-halt", Model::Create2);
        let t0 = Instant::now();
        let e = halt(&s, Duration::from_millis(50)).unwrap_err();
        assert!(t0.elapsed() >= Duration::from_millis(50));
        assert!(e.to_string().contains("/nonexistent/spfc-halt"), "{e}");
    }
}

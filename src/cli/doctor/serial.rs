//! The serial port (exists, this user may read and write it) and the robot behind it.

use super::Check;
use spfc_config::AgentConfig;
use spfc_hal::base::BaseError as _;
use std::ffi::CStr;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::Path;
use std::time::Duration;

pub(super) fn user_name() -> String {
    // SAFETY: getpwuid returns a pointer into static storage or null; read at once.
    unsafe {
        let pw = libc::getpwuid(libc::geteuid());
        if pw.is_null() {
            return format!("uid {}", libc::geteuid());
        }
        CStr::from_ptr((*pw).pw_name).to_string_lossy().into_owned()
    }
}

pub(super) fn group_name(gid: u32) -> String {
    // SAFETY: as in `user_name`.
    unsafe {
        let gr = libc::getgrgid(gid);
        if gr.is_null() {
            return gid.to_string();
        }
        CStr::from_ptr((*gr).gr_name).to_string_lossy().into_owned()
    }
}

pub(super) fn serial_port(port: &Path) -> Check {
    const C: &str = "serial port";
    let shown = port.display();
    let meta = match std::fs::metadata(port) {
        Ok(m) => m,
        Err(e) => {
            return Check::fail(
                C,
                format!("{shown}: {e}"),
                "plug in the Create's cable and power the robot; `ls -l /dev/ttyUSB* /dev/create` \
                 shows the device; for /dev/create install the udev rule with the cable's serial \
                 (scripts/install.sh --cable-serial, docs/guide/lab-bring-up.md) or set robot.port",
            );
        }
    };
    let real = std::fs::canonicalize(port).unwrap_or_else(|_| port.to_path_buf());
    let via = if real != port {
        format!("{shown} → {}", real.display())
    } else {
        shown.to_string()
    };
    if !meta.file_type().is_char_device() {
        return Check::fail(
            C,
            format!("{via} is not a character device"),
            "set robot.port to the serial device (e.g. /dev/create or /dev/ttyUSB0)",
        );
    }
    let group = group_name(meta.gid());
    let Ok(c) = std::ffi::CString::new(port.as_os_str().as_encoded_bytes()) else {
        return Check::fail(C, format!("{via}: NUL in path"), "fix robot.port");
    };
    // SAFETY: a valid NUL-terminated path; access only reads it.
    let writable = unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK) } == 0;
    let user = user_name();
    let mode = meta.mode() & 0o777;
    if writable {
        Check::ok(
            C,
            format!("{via} read/write for {user} (group {group}, mode {mode:o})"),
        )
    } else {
        Check::fail(
            C,
            format!("{via} not read/writable by {user} (group {group}, mode {mode:o})"),
            format!(
                "sudo usermod -aG {group} {user}, then log in again (the service gets it \
                 from SupplementaryGroups=dialout; the udev rule makes /dev/create group dialout)"
            ),
        )
    }
}

pub(super) fn robot(cfg: &AgentConfig, wait: Duration) -> Check {
    const C: &str = "robot";
    let mut s = crate::cli::run::base_settings(cfg);
    s.startup_timeout = wait;
    let baud = s.baud.unwrap_or(s.model.baud());
    let model = s.model;
    let port = s.port.clone();
    // Root may open a port another process holds exclusively: never start a robot under a
    // running agent's feet.
    if let Some(who) = crate::cli::base::stop::exclusive_holder(&port) {
        return Check::fail(
            C,
            format!("{} is in use by {who}", port.display()),
            "stop it first (a running agent: systemctl stop spfc@NAME), then run the doctor again",
        );
    }
    match spfc_hal::oi::Create::open(s) {
        Ok(mut robot) => {
            let st = robot.state();
            let _ = spfc_hal::base::Base::shutdown(&mut robot);
            Check::ok(
                C,
                format!(
                    "{model} answers at {baud} baud (mode {:?}, battery {:.1} V, {:.2}/{:.2} Ah); left stopped in Passive/Off",
                    st.mode, st.voltage_v, st.charge_ah, st.capacity_ah
                ),
            )
        }
        Err(e) => {
            let fix = if e.kind() == spfc_hal::base::BaseErrorKind::Protocol {
                "lift the robot off the charger and check the wheels are on the floor (wheel drop)"
                    .to_string()
            } else {
                format!(
                    "switch the robot on (Create 2: press Clean once; it sleeps after 5 min in \
                     Passive), check the cable, and that robot.model = {model} is right \
                     ({baud} baud; create1 57600, create2 115200)"
                )
            };
            Check::fail(C, e.to_string(), fix)
        }
    }
}

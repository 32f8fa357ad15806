//! One pseudo-terminal standing in for a robot's serial cable, with a stable symlink
//! (`DIR/createN`) to its slave side. Dropping the [`Plug`] is the unplug: master and slave
//! close (the host's reads see a hang-up) and the symlink goes away.
//!
//! A USB-serial tty ends with its last close, and with it the exclusive mode (TIOCEXCL) its
//! holder set; a pty lives as long as its master, so a host killed while holding the slave
//! exclusively would leave it closed to every ordinary user. The plug watches the slave's
//! closes (inotify) and, when nobody else holds it any more (`/proc`), clears the mode
//! (TIOCNXCL on its own descriptor), as the cable would. Run as an ordinary user it cannot
//! see another user's descriptors there, so it treats a port only they hold as free.

use serialport::SerialPort;
use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::{FromRawFd, IntoRawFd};
use std::path::{Path, PathBuf};

pub struct Plug {
    master: File,
    /// Held open so the slave keeps its raw termios and the master never reads EIO while no
    /// host is attached. Never read: the host's reads get every byte.
    _slave: serialport::TTYPort,
    link: PathBuf,
    /// Closes of the slave; `None` without inotify.
    closes: Option<Closes>,
    slave_path: PathBuf,
}

/// An inotify watch on the slave's device node for IN_CLOSE. (Opens cannot be counted:
/// inotify merges identical events queued back to back.)
struct Closes {
    fd: std::os::fd::OwnedFd,
}

impl Closes {
    fn watch(slave: &str) -> Option<Closes> {
        use std::os::fd::FromRawFd;
        let path = std::ffi::CString::new(slave).ok()?;
        // SAFETY: plain system calls; the fd is owned by the OwnedFd from here on.
        unsafe {
            let fd = libc::inotify_init1(libc::IN_NONBLOCK | libc::IN_CLOEXEC);
            if fd < 0 {
                return None;
            }
            let fd = std::os::fd::OwnedFd::from_raw_fd(fd);
            let mask = libc::IN_CLOSE_WRITE | libc::IN_CLOSE_NOWRITE;
            if libc::inotify_add_watch(std::os::fd::AsRawFd::as_raw_fd(&fd), path.as_ptr(), mask)
                < 0
            {
                return None;
            }
            Some(Closes { fd })
        }
    }

    /// Whether a close came since the last call (the queued events are taken).
    fn any(&mut self) -> bool {
        use std::os::fd::AsRawFd;
        let mut buf = [0u8; 1024];
        let mut any = false;
        // SAFETY: reads into a buffer of the length given; the fd is owned.
        while unsafe { libc::read(self.fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) } > 0 {
            any = true;
        }
        any
    }
}

impl Plug {
    /// Create a pty and point `link` at its slave (replacing a stale link).
    pub fn new(link: &Path) -> io::Result<Plug> {
        let (master, slave) = serialport::TTYPort::pair().map_err(io::Error::other)?;
        let name = slave
            .name()
            .ok_or_else(|| io::Error::other("pty slave has no name"))?;
        let fd = master.into_raw_fd();
        // SAFETY: `fd` was just released by `into_raw_fd`, so the File is its only owner.
        let master = unsafe { File::from_raw_fd(fd) };
        // SAFETY: fcntl on a valid, owned fd.
        let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
        if flags < 0 || unsafe { libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) } < 0 {
            return Err(io::Error::last_os_error());
        }
        let _ = std::fs::remove_file(link);
        std::os::unix::fs::symlink(&name, link)?;
        Ok(Plug {
            master,
            _slave: slave,
            link: link.to_path_buf(),
            closes: Closes::watch(&name),
            slave_path: PathBuf::from(name),
        })
    }

    /// After the host's last close, end the exclusive mode it left, as a cable's tty would.
    pub fn release_when_closed(&mut self) {
        use std::os::fd::AsRawFd;
        if self.closes.as_mut().is_some_and(Closes::any)
            && spfc_hal::oi::holders::holders(&self.slave_path).is_empty()
        {
            // SAFETY: TIOCNXCL takes no argument; the fd is owned by `_slave`.
            unsafe { libc::ioctl(self._slave.as_raw_fd(), libc::TIOCNXCL) };
        }
    }

    /// The baud rate the host set on its side (the slave's termios), if it is a standard one.
    /// A pty carries no real line, but its termios keeps the speed, so a host that opened
    /// the port at the wrong rate can be told apart.
    pub fn host_baud(&self) -> Option<u32> {
        use std::os::fd::AsRawFd;
        let fd = self._slave.as_raw_fd();
        // serialport sets arbitrary rates with termios2 (BOTHER), so read termios2 on Linux.
        #[cfg(target_os = "linux")]
        {
            let mut t = std::mem::MaybeUninit::<libc::termios2>::uninit();
            // SAFETY: TCGETS2 fills a termios2 on success; the fd is owned by `_slave`.
            if unsafe { libc::ioctl(fd, libc::TCGETS2, t.as_mut_ptr()) } != 0 {
                return None;
            }
            // SAFETY: initialised by the successful ioctl above.
            let t = unsafe { t.assume_init() };
            if t.c_cflag & libc::CBAUD == libc::BOTHER {
                return Some(t.c_ospeed);
            }
        }
        let mut t = std::mem::MaybeUninit::<libc::termios>::uninit();
        // SAFETY: tcgetattr fills `t` on success.
        if unsafe { libc::tcgetattr(fd, t.as_mut_ptr()) } != 0 {
            return None;
        }
        // SAFETY: initialised by the successful tcgetattr above; cfgetospeed only reads it.
        let speed = unsafe { libc::cfgetospeed(&t.assume_init()) };
        Some(match speed {
            libc::B9600 => 9_600,
            libc::B19200 => 19_200,
            libc::B38400 => 38_400,
            libc::B57600 => 57_600,
            libc::B115200 => 115_200,
            _ => return None,
        })
    }

    /// Bytes the host wrote, without blocking (0 if none).
    pub fn read(&mut self, buf: &mut [u8]) -> usize {
        // WouldBlock (nothing there) and errors alike mean: nothing to read now.
        self.master.read(buf).unwrap_or_default()
    }

    /// Send to the host without blocking; bytes that do not fit (no host reading) are lost,
    /// as on a real serial line.
    pub fn write(&mut self, bytes: &[u8]) {
        let _ = self.master.write(bytes);
    }
}

impl Drop for Plug {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.link);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsRawFd;
    use std::os::unix::fs::OpenOptionsExt;

    fn exclusive(p: &Plug) -> bool {
        let mut excl: libc::c_int = 0;
        // SAFETY: TIOCGEXCL writes one int; the fd is owned by the plug.
        let r = unsafe { libc::ioctl(p._slave.as_raw_fd(), libc::TIOCGEXCL, &mut excl) };
        r == 0 && excl != 0
    }

    fn open(link: &Path) -> File {
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
            .open(link)
            .unwrap()
    }

    /// A host that set TIOCEXCL and died (its descriptor closed, the mode never cleared): the
    /// mode ends at the last close, not while another process still holds the port.
    #[test]
    fn the_exclusive_mode_ends_at_the_hosts_last_close() {
        let dir = std::env::temp_dir().join(format!("lab-emu-pty-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("create1");
        let mut plug = Plug::new(&link).unwrap();
        // Another process (as the guardian is) holds the port: `sleep` with it as stdin.
        let mut guardian = std::process::Command::new("sleep")
            .arg("30")
            .stdin(open(&link))
            .spawn()
            .unwrap();
        let host = open(&link);
        // SAFETY: TIOCEXCL takes no argument.
        assert_eq!(unsafe { libc::ioctl(host.as_raw_fd(), libc::TIOCEXCL) }, 0);
        drop(host);
        plug.release_when_closed();
        assert!(
            exclusive(&plug),
            "cleared while the guardian still held the port"
        );
        guardian.kill().unwrap();
        guardian.wait().unwrap();
        plug.release_when_closed();
        assert!(!exclusive(&plug), "still exclusive after the last close");
        drop(plug);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

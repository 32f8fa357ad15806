//! One pseudo-terminal standing in for a robot's serial cable, with a stable symlink
//! (`DIR/createN`) to its slave side. Dropping the [`Plug`] is the unplug: master and slave
//! close (the host's reads see a hang-up) and the symlink goes away.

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

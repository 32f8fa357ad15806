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

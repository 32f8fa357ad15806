//! `spfc demo --record-replay`: what an outsider who only listens to the lab's network can do
//! with what they heard. Every datagram sent to an agent — plans, stop-all and
//! resume, the neighbours' state messages — passes a recorder that keeps a copy and forwards it
//! (the formation file lists the recorder's port; the agent binds its own port behind it).
//! When the formation is parked at the end, the demo plays the whole recording back to every
//! agent directly, once as it is and once after restarting one agent (its state folder kept):
//! nothing may move, and each agent must count every played-back datagram as a rejection.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// The datagrams recorded for each agent, in arrival order.
pub type Recording = Vec<Vec<Vec<u8>>>;

pub struct Recorder {
    log: Arc<Mutex<Recording>>,
    frozen: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Recorder {
    /// One relay thread per agent: `socks[i]` (the listed address) forwards to `to[i]`.
    pub fn start(socks: Vec<UdpSocket>, to: Vec<SocketAddr>) -> Recorder {
        let log = Arc::new(Mutex::new(vec![Vec::new(); socks.len()]));
        let frozen = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let threads = socks
            .into_iter()
            .zip(to)
            .enumerate()
            .map(|(i, (sock, to))| {
                let (log, frozen, stop) = (log.clone(), frozen.clone(), stop.clone());
                std::thread::spawn(move || {
                    let _ = sock.set_read_timeout(Some(Duration::from_millis(50)));
                    let mut buf = [0u8; 2048];
                    while !stop.load(Ordering::Relaxed) {
                        let Ok(n) = sock.recv(&mut buf) else {
                            continue;
                        };
                        if !frozen.load(Ordering::Relaxed)
                            && let Ok(mut l) = log.lock()
                        {
                            l[i].push(buf[..n].to_vec());
                        }
                        let _ = sock.send_to(&buf[..n], to);
                    }
                })
            })
            .collect();
        Recorder {
            log,
            frozen,
            stop,
            threads,
        }
    }

    /// Stop recording (forwarding goes on) and return what was recorded.
    pub fn freeze(&self) -> Recording {
        self.frozen.store(true, Ordering::SeqCst);
        self.log.lock().map(|l| l.clone()).unwrap_or_default()
    }

    pub fn finish(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Play `rec[i]` back to `to[i]` for every agent, 0.2 ms apart (loopback: nothing is lost).
pub fn play(rec: &Recording, to: &[SocketAddr]) -> std::io::Result<()> {
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    for (datagrams, to) in rec.iter().zip(to) {
        for d in datagrams {
            sock.send_to(d, to)?;
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    Ok(())
}

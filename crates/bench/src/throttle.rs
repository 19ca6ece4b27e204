//! A link of limited bandwidth on loopback for the benchmarks: a TCP proxy in front of a host
//! that sends what the host sends towards the client no faster than a given rate, all the
//! connections of a session sharing it (as one user's link does). Requests towards the host pass
//! unpaced: they are small.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Result;

/// The proxy; stops accepting when dropped (open connections end with their peers).
pub(crate) struct Throttle {
    /// `host:port` the client connects to.
    pub(crate) address: String,
    stop: Arc<AtomicBool>,
}

/// When the shared link is next free.
struct Link {
    bits_per_second: f64,
    free_at: Mutex<Instant>,
}

impl Link {
    /// Waits until `bytes` more fit the rate.
    fn pace(&self, bytes: usize) {
        let wait_until = {
            let mut free_at = self.free_at.lock().expect("the link's clock");
            let start = (*free_at).max(Instant::now());
            *free_at = start + Duration::from_secs_f64(bytes as f64 * 8.0 / self.bits_per_second);
            *free_at
        };
        let now = Instant::now();
        if wait_until > now {
            std::thread::sleep(wait_until - now);
        }
    }
}

fn pump(mut from: TcpStream, mut to: TcpStream, link: Option<Arc<Link>>) {
    let mut buffer = vec![0u8; 16 * 1024];
    loop {
        match from.read(&mut buffer) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                if let Some(link) = &link {
                    link.pace(n);
                }
                if to.write_all(&buffer[..n]).is_err() {
                    break;
                }
            }
        }
    }
    let _ = to.shutdown(Shutdown::Write);
}

impl Throttle {
    /// A proxy on 127.0.0.1 in front of `target` (`host:port`), `megabits` per second towards
    /// the client.
    pub(crate) fn start(target: &str, megabits: f64) -> Result<Throttle> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        let address = listener.local_addr()?.to_string();
        listener.set_nonblocking(true)?;
        let stop = Arc::new(AtomicBool::new(false));
        let link =
            Arc::new(Link { bits_per_second: megabits * 1e6, free_at: Mutex::new(Instant::now()) });
        let (target, stopping) = (target.to_string(), stop.clone());
        std::thread::spawn(move || {
            while !stopping.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((client, _)) => {
                        let _ = client.set_nonblocking(false);
                        let Ok(host) = TcpStream::connect(&target) else { continue };
                        let _ = (client.set_nodelay(true), host.set_nodelay(true));
                        let (Ok(client2), Ok(host2)) = (client.try_clone(), host.try_clone())
                        else {
                            continue;
                        };
                        std::thread::spawn(move || pump(client, host, None));
                        let link = link.clone();
                        std::thread::spawn(move || pump(host2, client2, Some(link)));
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        });
        Ok(Throttle { address, stop })
    }
}

impl Drop for Throttle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

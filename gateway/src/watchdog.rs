//! systemd integration without a dependency: `sd_notify` datagrams over `$NOTIFY_SOCKET`.
//!
//! The service sends `READY=1` once the bus is open and the loop runs, `WATCHDOG=1` at half the
//! `WatchdogSec` interval systemd passes in `$WATCHDOG_USEC` (only while the control loop is
//! making cycles, so a hung loop gets the service restarted), `STATUS=...` lines, and
//! `STOPPING=1` on shutdown. Without `$NOTIFY_SOCKET` (not started by systemd) every call is a
//! no-op.

use std::io;
use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::Duration;

/// Where the notifications go.
#[derive(Debug)]
pub struct Notifier {
    socket: Option<(UnixDatagram, Target)>,
    watchdog: Option<Duration>,
}

#[derive(Debug, Clone)]
enum Target {
    Path(PathBuf),
    Abstract(Vec<u8>),
}

impl Notifier {
    /// From the environment (`NOTIFY_SOCKET`, `WATCHDOG_USEC`, `WATCHDOG_PID`).
    pub fn from_env() -> io::Result<Self> {
        let socket = std::env::var_os("NOTIFY_SOCKET");
        let usec = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|v| v.parse::<u64>().ok());
        let pid_ok = std::env::var("WATCHDOG_PID")
            .ok()
            .and_then(|v| v.parse::<u32>().ok())
            .is_none_or(|p| p == std::process::id());
        Self::new(
            socket.map(|s| s.to_string_lossy().into_owned()).as_deref(),
            usec.filter(|_| pid_ok).map(Duration::from_micros),
        )
    }

    /// Notifier for a given socket address (`/path` or `@abstract`) and watchdog interval.
    pub fn new(socket: Option<&str>, watchdog: Option<Duration>) -> io::Result<Self> {
        let socket = match socket {
            None | Some("") => None,
            Some(addr) => {
                let target = match addr.strip_prefix('@') {
                    Some(name) => Target::Abstract(name.as_bytes().to_vec()),
                    None => Target::Path(PathBuf::from(addr)),
                };
                Some((UnixDatagram::unbound()?, target))
            }
        };
        Ok(Notifier { socket, watchdog })
    }

    /// A notifier that does nothing.
    pub fn disabled() -> Self {
        Notifier {
            socket: None,
            watchdog: None,
        }
    }

    /// Whether systemd listens.
    pub fn enabled(&self) -> bool {
        self.socket.is_some()
    }

    /// How often to send `WATCHDOG=1` (half of `WatchdogSec`), when the watchdog is on.
    pub fn watchdog_period(&self) -> Option<Duration> {
        self.watchdog.map(|w| w / 2)
    }

    /// Sends one notification (`READY=1`, `WATCHDOG=1`, `STATUS=...`, ...).
    pub fn notify(&self, state: &str) -> io::Result<()> {
        let Some((sock, target)) = &self.socket else {
            return Ok(());
        };
        match target {
            Target::Path(p) => sock.send_to(state.as_bytes(), p).map(|_| ()),
            Target::Abstract(name) => {
                use std::os::linux::net::SocketAddrExt;
                let addr = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
                sock.send_to_addr(state.as_bytes(), &addr).map(|_| ())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn sends_datagrams_to_a_path_socket() {
        let dir = std::env::temp_dir().join(format!("wipcar-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let listener = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::new(path.to_str(), Some(Duration::from_secs(2))).unwrap();
        assert!(n.enabled());
        assert_eq!(n.watchdog_period(), Some(Duration::from_secs(1)));
        n.notify("READY=1").unwrap();
        n.notify("WATCHDOG=1").unwrap();
        let mut buf = [0u8; 64];
        let k = listener.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"READY=1");
        let k = listener.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"WATCHDOG=1");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn abstract_socket_and_disabled() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("wipcar-notify-test-{}", std::process::id());
        let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let listener = UnixDatagram::bind_addr(&addr).unwrap();
        let n = Notifier::new(Some(&format!("@{name}")), None).unwrap();
        n.notify("STATUS=armed").unwrap();
        let mut buf = [0u8; 64];
        let k = listener.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"STATUS=armed");
        assert_eq!(n.watchdog_period(), None);
        let off = Notifier::disabled();
        assert!(!off.enabled());
        off.notify("READY=1").unwrap();
        assert!(!Notifier::new(Some(""), None).unwrap().enabled());
    }
}

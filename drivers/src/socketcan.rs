//! SocketCAN transport (Linux `vcan0`, `can0`, ...), on the socketcan crate.
//!
//! The socket is the socketcan crate's raw `CanFdSocket` (`CAN_RAW_FD_FRAMES` on: it reads and
//! writes classic and CAN FD frames; an FD frame sent on an interface whose MTU is classic,
//! `CAN_MTU`, is refused by the kernel, reported as a send error; a vcan is created with the
//! FD MTU, so a classic one is set to 16), non-blocking,
//! in a tokio `AsyncFd` for the async `send`/`recv`; the same socket is read directly by `try_recv` and by the blocking
//! `recv_timeout` (`ppoll(2)` with nanosecond timeout, then a read), which a control thread
//! uses so a frame reaches it without a hand-off through another thread.
//!
//! - Kernel id filters (`CAN_RAW_FILTER`) from [`IdFilter`]s.
//! - All error classes enabled (`CAN_RAW_ERR_FILTER`); error frames are not handed out as
//!   frames but decoded into the [`BusStatus`] by [`BusStateTracker`].
//! - Receive time: the injected clock (use a real one,
//!   [`MonotonicClock`](crate::MonotonicClock), `CLOCK_MONOTONIC`) read when the driver reads
//!   the frame, on every receive (`recv`, `try_recv`, `recv_timeout`). The kernel's receive
//!   stamps (`SO_TIMESTAMPNS`) are on the wall clock, `CLOCK_REALTIME`, which steps when it is
//!   set (NTP at boot on a computer without an RTC): mapped onto the gateway's clock, a step
//!   forward made every frame look fresh for the length of the step. They are kept apart in
//!   [`RxFrame::kernel`] (see [`stamp`]), for ordering and for the time a frame waited in the
//!   kernel, never for freshness.
//! - Not seen by this transport: frames dropped by the kernel when the socket buffer is full
//!   (`SO_RXQ_OVFL` is not exposed by the crate); controller overflows reported by error
//!   frames are counted.

use std::io;
use std::sync::Mutex;
use std::time::{Duration, SystemTime};

use socketcan::{EmbeddedFrame, Socket, SocketOptions};
use tokio::io::Interest;
use tokio::io::unix::AsyncFd;
use wipcar_dbc::{CanFrame, CanId, FD_LENGTHS, FdFlags, MAX_FD_LEN};

use crate::Error;
use crate::bus::CanBus;
use crate::clock::SharedClock;
use crate::frame::{IdFilter, KernelStamp, RxFrame};
use crate::state::{BusStateTracker, BusStatus};

/// How long `send` retries when the interface's transmit queue is full (`ENOBUFS`).
const ENOBUFS_RETRY_FOR: Duration = Duration::from_secs(1);
const ENOBUFS_BACKOFF: Duration = Duration::from_micros(200);

/// A raw CAN socket bound to one interface.
#[derive(Debug)]
pub struct SocketCanBus {
    sock: AsyncFd<socketcan::CanFdSocket>,
    iface: String,
    clock: SharedClock,
    tracker: Mutex<BusStateTracker>,
}

/// Convert to the socketcan crate's frame: a classic data frame or an FD frame (its flags
/// kept; the kernel sets `CANFD_FDF`).
pub fn to_socketcan(frame: &CanFrame) -> Result<socketcan::CanAnyFrame, Error> {
    let id: socketcan::Id = match frame.id() {
        CanId::Standard(raw) => socketcan::StandardId::new(raw)
            .map(socketcan::Id::Standard)
            .ok_or(wipcar_dbc::FrameError::IdOutOfRange {
                id: u32::from(raw),
                extended: false,
            })?,
        CanId::Extended(raw) => socketcan::ExtendedId::new(raw)
            .map(socketcan::Id::Extended)
            .ok_or(wipcar_dbc::FrameError::IdOutOfRange {
                id: raw,
                extended: true,
            })?,
    };
    match frame.fd_flags() {
        None => socketcan::CanDataFrame::new(id, frame.data())
            .map(socketcan::CanAnyFrame::Normal)
            .ok_or(Error::Frame(wipcar_dbc::FrameError::TooLong {
                len: frame.len(),
            })),
        Some(f) => {
            let mut flags = socketcan::id::FdFlags::empty();
            flags.set(socketcan::id::FdFlags::BRS, f.brs);
            flags.set(socketcan::id::FdFlags::ESI, f.esi);
            socketcan::CanFdFrame::with_flags(id, frame.data(), flags)
                .map(socketcan::CanAnyFrame::Fd)
                .ok_or(Error::Frame(wipcar_dbc::FrameError::FdLength {
                    len: frame.len(),
                }))
        }
    }
}

/// Convert a socketcan classic data frame to the shared frame type.
pub fn from_socketcan(frame: &socketcan::CanDataFrame) -> Result<CanFrame, Error> {
    Ok(CanFrame::new(id_of(frame.id()), frame.data())?)
}

/// Convert a socketcan FD frame to the shared frame type. A length between the FD lengths
/// (possible on vcan, whose frames no controller puts on a wire) is padded with zeros to the
/// next one, as a controller's DLC would round it.
pub fn from_socketcan_fd(frame: &socketcan::CanFdFrame) -> Result<CanFrame, Error> {
    let data = frame.data();
    let len = FD_LENGTHS
        .iter()
        .copied()
        .find(|&l| l >= data.len())
        .ok_or(wipcar_dbc::FrameError::FdLength { len: data.len() })?;
    let mut padded = [0u8; MAX_FD_LEN];
    padded[..data.len()].copy_from_slice(data);
    let flags = FdFlags {
        brs: frame.is_brs(),
        esi: frame.is_esi(),
    };
    Ok(CanFrame::new_fd(id_of(frame.id()), &padded[..len], flags)?)
}

fn id_of(id: socketcan::Id) -> CanId {
    match id {
        socketcan::Id::Standard(s) => CanId::Standard(s.as_raw()),
        socketcan::Id::Extended(e) => CanId::Extended(e.as_raw()),
    }
}

impl SocketCanBus {
    /// Open `iface`, not receiving own frames.
    pub fn open(iface: &str, clock: SharedClock) -> Result<Self, Error> {
        SocketCanBus::open_with(iface, clock, false)
    }

    /// Open `iface`; `receive_own` also delivers the frames this socket sends.
    /// Must be called inside a tokio runtime (the socket registers with its reactor).
    pub fn open_with(iface: &str, clock: SharedClock, receive_own: bool) -> Result<Self, Error> {
        let ctx = |what: &str| format!("SocketCAN {iface}: {what}");
        let sock = socketcan::CanFdSocket::open(iface).map_err(|e| Error::io(ctx("open"), e))?;
        sock.set_nonblocking(true)
            .map_err(|e| Error::io(ctx("set non-blocking"), e))?;
        sock.set_error_filter_accept_all()
            .map_err(|e| Error::io(ctx("enable error frames"), e))?;
        sock.set_recv_timestamp(true)
            .map_err(|e| Error::io(ctx("enable SO_TIMESTAMPNS"), e))?;
        sock.set_recv_own_msgs(receive_own)
            .map_err(|e| Error::io(ctx("set CAN_RAW_RECV_OWN_MSGS"), e))?;
        if tokio::runtime::Handle::try_current().is_err() {
            return Err(Error::io(
                ctx("register with tokio"),
                io::Error::other("not inside a tokio runtime"),
            ));
        }
        // SAFETY: the `CanSocket` owns its descriptor (a `socket2::Socket`): it stays open, and
        // `as_raw_fd` returns that same descriptor, until the `CanSocket` is dropped, which
        // happens only with the `AsyncFd` that owns it.
        #[allow(unsafe_code)]
        let sock = unsafe { AsyncFd::register(sock) }
            .map_err(|e| Error::io(ctx("register with tokio"), e.into_parts().1))?;
        Ok(SocketCanBus {
            sock,
            iface: iface.to_string(),
            clock,
            tracker: Mutex::new(BusStateTracker::new()),
        })
    }

    /// Set the socket's receive buffer (`SO_RCVBUF`, bytes; the kernel doubles it and caps it
    /// at `net.core.rmem_max`). A bigger buffer rides out longer reader stalls without loss.
    pub fn set_recv_buffer(&self, bytes: usize) -> Result<(), Error> {
        let val = i32::try_from(bytes).unwrap_or(i32::MAX);
        self.sock
            .get_ref()
            .set_socket_option_int(SOL_SOCKET, SO_RCVBUF, val)
            .map_err(|e| Error::io(format!("SocketCAN {}: set SO_RCVBUF", self.iface), e))
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// The error class mask set on the socket (read back from the kernel).
    pub fn error_filter(&self) -> Result<u32, Error> {
        self.sock
            .get_ref()
            .error_filter()
            .map_err(|e| Error::io(format!("SocketCAN {}: read error filter", self.iface), e))
    }

    fn tracker(&self) -> std::sync::MutexGuard<'_, BusStateTracker> {
        self.tracker.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Turn one kernel read (the frame and the kernel's stamp) into a frame for the caller,
    /// or `None` for an error/remote frame (consumed into the bus state). Called right after
    /// the read: the clocks read here are the frame's receive time.
    fn accept(
        &self,
        raw: socketcan::CanAnyFrame,
        kernel: SystemTime,
    ) -> Result<Option<RxFrame>, Error> {
        let read_at = self.clock.now();
        let wall_at_read = SystemTime::now();
        let data = match raw {
            socketcan::CanAnyFrame::Normal(d) => Some(from_socketcan(&d)?),
            socketcan::CanAnyFrame::Fd(f) => Some(from_socketcan_fd(&f)?),
            socketcan::CanAnyFrame::Error(e) => {
                let mut data = [0u8; 8];
                let n = e.data().len().min(8);
                data[..n].copy_from_slice(&e.data()[..n]);
                let class = e.error_bits();
                self.tracker().apply_error_frame(class, &data);
                tracing::warn!(iface = %self.iface, class = format_args!("{class:#x}"), data = ?data, "CAN error frame");
                None
            }
            socketcan::CanAnyFrame::Remote(_) => {
                tracing::debug!(iface = %self.iface, "remote frame ignored");
                None
            }
        };
        Ok(data.map(|frame| {
            let mut t = self.tracker();
            let s = t.status_mut();
            s.rx_frames = s.rx_frames.saturating_add(1);
            stamp(frame, read_at, kernel, wall_at_read)
        }))
    }

    fn rx_error(&self, e: io::Error) -> Error {
        Error::io(format!("SocketCAN {}: receive", self.iface), e)
    }

    /// Waits up to `timeout` (nanosecond resolution) for the socket to become readable.
    fn wait_readable(&self, timeout: Duration) -> Result<(), Error> {
        use nix::poll::{PollFd, PollFlags, ppoll};
        use std::os::fd::AsFd;
        let mut fds = [PollFd::new(self.sock.get_ref().as_fd(), PollFlags::POLLIN)];
        let ts = nix::sys::time::TimeSpec::from_duration(timeout);
        match ppoll(&mut fds, Some(ts), None) {
            Ok(_) | Err(nix::errno::Errno::EINTR) => Ok(()),
            Err(e) => Err(self.rx_error(io::Error::from(e))),
        }
    }

    fn count_tx(&self) {
        let mut t = self.tracker();
        let s = t.status_mut();
        s.tx_frames = s.tx_frames.saturating_add(1);
    }
}

/// How this transport stamps a frame it has just read: the receive time is `read_at`, the
/// injected monotonic clock read just after the read, whatever the kernel's wall-clock stamp
/// `kernel` says; `kernel` is kept in [`RxFrame::kernel`] with the time the frame waited in the
/// kernel, measured against `wall_at_read` (the wall clock read with `read_at`).
///
/// Public so that tests elsewhere (the gateway's clock-step test) feed frames stamped exactly
/// as this transport stamps them, with kernel stamps a wall-clock step away.
pub fn stamp(
    frame: CanFrame,
    read_at: Duration,
    kernel: SystemTime,
    wall_at_read: SystemTime,
) -> RxFrame {
    RxFrame {
        frame,
        timestamp: read_at,
        kernel: Some(KernelStamp {
            wall: kernel,
            waited: wall_at_read
                .duration_since(kernel)
                .unwrap_or(Duration::ZERO),
        }),
    }
}

fn is_enobufs(e: &io::Error) -> bool {
    e.raw_os_error() == Some(libc_enobufs())
}

// Linux socket option numbers (asm-generic/socket.h), to avoid a libc dependency.
const SOL_SOCKET: i32 = 1;
const SO_RCVBUF: i32 = 8;

const fn libc_enobufs() -> i32 {
    // ENOBUFS on Linux (asm-generic/errno.h).
    105
}

impl CanBus for SocketCanBus {
    async fn send(&self, frame: CanFrame) -> Result<(), Error> {
        let raw = to_socketcan(&frame)?;
        let mut waited = Duration::ZERO;
        loop {
            let res = self
                .sock
                .async_io(Interest::WRITABLE, |s| s.write_frame(&raw))
                .await;
            match res {
                Ok(()) => {
                    self.count_tx();
                    return Ok(());
                }
                // The interface queue is full: the kernel does not signal writability for this,
                // so back off briefly and retry (bounded).
                Err(e) if is_enobufs(&e) && waited < ENOBUFS_RETRY_FOR => {
                    tokio::time::sleep(ENOBUFS_BACKOFF).await;
                    waited += ENOBUFS_BACKOFF;
                }
                Err(e) => return Err(Error::io(format!("SocketCAN {}: send", self.iface), e)),
            }
        }
    }

    fn try_send(&self, frame: CanFrame) -> Result<(), Error> {
        let raw = to_socketcan(&frame)?;
        match self.sock.get_ref().write_frame(&raw) {
            Ok(()) => {
                self.count_tx();
                Ok(())
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock || is_enobufs(&e) => {
                Err(Error::TxQueueFull)
            }
            Err(e) => Err(Error::io(format!("SocketCAN {}: send", self.iface), e)),
        }
    }

    async fn recv(&self) -> Result<RxFrame, Error> {
        loop {
            let (raw, ts) = self
                .sock
                .async_io(Interest::READABLE, |s| s.read_frame_with_timestamp())
                .await
                .map_err(|e| self.rx_error(e))?;
            if let Some(rx) = self.accept(raw, ts)? {
                return Ok(rx);
            }
        }
    }

    fn try_recv(&self) -> Result<Option<RxFrame>, Error> {
        loop {
            match self.sock.get_ref().read_frame_with_timestamp() {
                Ok((raw, ts)) => {
                    if let Some(rx) = self.accept(raw, ts)? {
                        return Ok(Some(rx));
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) => return Err(self.rx_error(e)),
            }
        }
    }

    fn recv_timeout(&self, timeout: Duration) -> Result<Option<RxFrame>, Error> {
        let deadline = crate::queue::Deadline::after(timeout);
        loop {
            if let Some(rx) = self.try_recv()? {
                return Ok(Some(rx));
            }
            let Some(left) = deadline.left() else {
                return Ok(None);
            };
            self.wait_readable(left)?;
        }
    }

    fn set_filters(&self, filters: &[IdFilter]) -> Result<(), Error> {
        let kernel: Vec<socketcan::CanFilter> = filters
            .iter()
            .map(|f| socketcan::CanFilter::new(f.id, f.mask))
            .collect();
        let res = if kernel.is_empty() {
            self.sock.get_ref().set_filter_drop_all()
        } else {
            self.sock.get_ref().set_filters(&kernel)
        };
        res.map_err(|e| Error::io(format!("SocketCAN {}: set filters", self.iface), e))
    }

    fn status(&self) -> BusStatus {
        self.tracker().status()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn frames_convert_both_ways() {
        for id in [
            CanId::Standard(0x7FF),
            CanId::Standard(0),
            CanId::Extended(0x1FFF_FFFF),
        ] {
            let f = CanFrame::new(id, &[1, 2, 3]).unwrap();
            let s = to_socketcan(&f).unwrap();
            let socketcan::CanAnyFrame::Normal(d) = s else {
                panic!("data frame expected")
            };
            assert_eq!(from_socketcan(&d).unwrap(), f);
            for (brs, esi) in [(false, false), (true, false), (false, true), (true, true)] {
                let payload: Vec<u8> = (0..48).collect();
                let f = CanFrame::new_fd(id, &payload, FdFlags { brs, esi }).unwrap();
                let socketcan::CanAnyFrame::Fd(d) = to_socketcan(&f).unwrap() else {
                    panic!("FD frame expected")
                };
                assert_eq!(from_socketcan_fd(&d).unwrap(), f);
            }
        }
        // vcan carries any FD length; the frame is padded to the next FD length.
        let odd = socketcan::CanFdFrame::with_flags(
            socketcan::StandardId::new(0x10).unwrap(),
            &[9; 10],
            socketcan::id::FdFlags::BRS,
        )
        .unwrap();
        let f = from_socketcan_fd(&odd).unwrap();
        assert_eq!(f.len(), 12);
        assert_eq!(f.data(), &[9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 0, 0]);
    }

    #[test]
    fn the_receive_time_is_the_read_whatever_the_kernel_stamp_says() {
        let f = CanFrame::new(CanId::Standard(0x80), &[1]).unwrap();
        let read_at = Duration::from_millis(1500);
        let wall = SystemTime::UNIX_EPOCH + Duration::from_secs(1_800_000_000);
        let ahead = wall + Duration::from_secs(10);
        let behind = wall - Duration::from_secs(10);
        // An ordinary frame: read 300 us after the kernel stamped it.
        let rx = stamp(f, read_at, wall, wall + Duration::from_micros(300));
        assert_eq!(rx.frame, f);
        assert_eq!(rx.timestamp, read_at);
        assert_eq!(
            rx.kernel,
            Some(KernelStamp {
                wall,
                waited: Duration::from_micros(300)
            })
        );
        // Stamped 10 s in the future (the wall clock stepped back between the stamp and the
        // read): the receive time is still the read's, the wait is not negative.
        let rx = stamp(f, read_at, ahead, wall);
        assert_eq!(rx.timestamp, read_at);
        assert_eq!(rx.kernel.unwrap().wall, ahead);
        assert_eq!(rx.kernel.unwrap().waited, Duration::ZERO);
        // Stamped 10 s in the past (a step forward in between): the receive time is the
        // read's; only the wait shows the step.
        let rx = stamp(f, read_at, behind, wall);
        assert_eq!(rx.timestamp, read_at);
        assert_eq!(rx.kernel.unwrap().waited, Duration::from_secs(10));
    }

    #[test]
    fn opening_without_af_can_is_a_clear_error() {
        // On this host the kernel has no CAN: the error must name the interface and the step.
        // (On a host with vcan, a missing interface fails the same way.)
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let e = SocketCanBus::open("wipcarnone0", crate::MonotonicClock::shared())
                .expect_err("no such interface");
            let msg = e.to_string();
            assert!(msg.contains("SocketCAN wipcarnone0: open"), "{msg}");
        });
    }
}

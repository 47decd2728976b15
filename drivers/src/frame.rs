//! Received frames and identifier filters.

use std::time::{Duration, SystemTime};

use wipcar_dbc::{CanFrame, CanId};

/// A frame as received from a bus, with the time it arrived.
///
/// The contract of [`timestamp`](Self::timestamp), the same for every transport: it is read
/// from the transport's injected [`Clock`](crate::Clock), which is monotonic (it cannot step),
/// at the moment the transport took the frame in, and never from the wall clock. It is the time
/// every freshness check, timeout and deadline of the gateway is judged on, so a wall-clock step
/// (NTP at boot on a computer without an RTC, an operator's `date -s`) can neither keep a silent
/// node fresh nor make a live one look stale. Per transport:
///
/// - SocketCAN: the clock read when the driver reads the frame from the socket (just after
///   `recvmsg`); the kernel's own wall-clock stamp is kept apart in
///   [`kernel`](Self::kernel).
/// - In-process bus: the bus's clock when the frame is delivered into the receiver's queue
///   (the sender's `send`, under the bus lock).
/// - socketcand client: the client's clock when its reader task parses the frame off the TCP
///   stream (the server's timestamp in the message is ignored).
/// - Lockstep on the bus (the gateway's bus clock, the simulator's bus lockstep): the simulated
///   time of the step the frame belongs to, set by the stepping code; no real clock at all.
///
/// A candump replay does not stamp frames: it sends them onto one of these buses, which stamps
/// them as above (the log's timestamps only pace the replay).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RxFrame {
    /// The frame.
    pub frame: CanFrame,
    /// Receive time on the transport's monotonic [`Clock`](crate::Clock) (time since the
    /// clock's epoch), taken when the transport took the frame in: see the type's contract.
    pub timestamp: Duration,
    /// The kernel's receive stamp, on transports that have one (SocketCAN), else `None`. For
    /// ordering frames against other kernel-stamped records (candump logs) and for measuring
    /// how long a frame waited in the kernel; never for freshness or timeouts.
    pub kernel: Option<KernelStamp>,
}

impl RxFrame {
    /// When the frame reached this host, on the transport's clock: `timestamp` less the time
    /// it waited in the kernel (SocketCAN stamps a frame when the driver reads it), else
    /// `timestamp`. For telling frames that came before an instant (the control loop's start)
    /// from frames that came after; freshness stays on `timestamp`.
    pub fn arrived(&self) -> Duration {
        self.kernel
            .map_or(self.timestamp, |k| self.timestamp.saturating_sub(k.waited))
    }

    /// A frame received at `timestamp`, without a kernel stamp.
    pub fn new(frame: CanFrame, timestamp: Duration) -> Self {
        RxFrame {
            frame,
            timestamp,
            kernel: None,
        }
    }
}

/// The kernel's receive stamp of a frame (SocketCAN's `SO_TIMESTAMPNS`).
///
/// The kernel stamps with `CLOCK_REALTIME`, the wall clock, which steps when it is set: so this
/// stamp can lie seconds in the future or the past of the frame's real arrival. That is why it
/// is kept beside [`RxFrame::timestamp`] and not used for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct KernelStamp {
    /// The kernel's wall-clock time of reception.
    pub wall: SystemTime,
    /// How long the frame waited in the kernel before the driver read it: the wall clock read
    /// just after the read minus [`wall`](Self::wall), zero when that is negative (the wall
    /// clock stepped back in between). A wall-clock step that falls between the kernel's stamp
    /// and the read makes it wrong by the step's size.
    pub waited: Duration,
}

/// SocketCAN's flag for a 29-bit identifier inside a filter id or mask.
pub const EFF_FLAG: u32 = 0x8000_0000;
/// Mask of the 29 identifier bits of an extended id.
pub const EFF_MASK: u32 = 0x1FFF_FFFF;
/// Mask of the 11 identifier bits of a standard id.
pub const SFF_MASK: u32 = 0x7FF;

/// An acceptance filter with SocketCAN semantics: a frame passes when
/// `(frame_id & mask) == (id & mask)`, where both ids carry [`EFF_FLAG`] for extended frames.
///
/// A set of filters accepts a frame when any one of them does; an empty set accepts nothing
/// (as in SocketCAN). [`IdFilter::ACCEPT_ALL`] is what every transport starts with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct IdFilter {
    /// The identifier to compare with, in SocketCAN encoding (bit 31 = extended).
    pub id: u32,
    /// The bits that must match, in SocketCAN encoding (bit 31 = the format must match).
    pub mask: u32,
}

impl IdFilter {
    /// Accept every frame (mask 0).
    pub const ACCEPT_ALL: IdFilter = IdFilter { id: 0, mask: 0 };

    /// Accept exactly one identifier (and only in its format).
    pub fn exact(id: CanId) -> Self {
        match id {
            CanId::Standard(_) => IdFilter {
                id: encode(id),
                mask: EFF_FLAG | SFF_MASK,
            },
            CanId::Extended(_) => IdFilter {
                id: encode(id),
                mask: EFF_FLAG | EFF_MASK,
            },
        }
    }

    /// Accept ids of the same format as `id` whose bits under `mask` (identifier bits only,
    /// e.g. `0x7F0`) equal those of `id`.
    pub fn masked(id: CanId, mask: u32) -> Self {
        let bits = if id.is_extended() { EFF_MASK } else { SFF_MASK };
        IdFilter {
            id: encode(id),
            mask: EFF_FLAG | (mask & bits),
        }
    }

    /// Whether this filter accepts the identifier.
    pub fn matches(&self, id: CanId) -> bool {
        (encode(id) & self.mask) == (self.id & self.mask)
    }

    /// Whether any filter of the set accepts the identifier (false for an empty set).
    pub fn any_matches(filters: &[IdFilter], id: CanId) -> bool {
        filters.iter().any(|f| f.matches(id))
    }
}

/// The SocketCAN encoding of an identifier (bit 31 set for extended ids).
pub fn encode(id: CanId) -> u32 {
    match id {
        CanId::Standard(raw) => u32::from(raw) & SFF_MASK,
        CanId::Extended(raw) => (raw & EFF_MASK) | EFF_FLAG,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_arrived_when_it_reached_the_kernel() {
        let f = CanFrame::new(CanId::Standard(0x80), &[1]).unwrap_or_else(|e| panic!("{e}"));
        let plain = RxFrame::new(f, Duration::from_millis(50));
        assert_eq!(plain.arrived(), Duration::from_millis(50));
        let waited = |waited: Duration| RxFrame {
            kernel: Some(KernelStamp {
                wall: SystemTime::UNIX_EPOCH,
                waited,
            }),
            ..plain
        };
        assert_eq!(
            waited(Duration::from_millis(30)).arrived(),
            Duration::from_millis(20)
        );
        // A wait longer than the clock's time (a stepped wall clock) stops at zero.
        assert_eq!(waited(Duration::from_secs(9)).arrived(), Duration::ZERO);
    }

    #[test]
    fn filters_follow_socketcan_semantics() {
        let s80 = CanId::Standard(0x80);
        let s81 = CanId::Standard(0x81);
        let e80 = CanId::Extended(0x80);
        let exact = IdFilter::exact(s80);
        assert!(exact.matches(s80));
        assert!(!exact.matches(s81));
        assert!(!exact.matches(e80), "format must match");
        let block = IdFilter::masked(CanId::Standard(0x120), 0x7F0);
        assert!(block.matches(CanId::Standard(0x121)));
        assert!(!block.matches(CanId::Standard(0x110)));
        assert!(IdFilter::ACCEPT_ALL.matches(e80));
        assert!(IdFilter::ACCEPT_ALL.matches(s81));
        assert!(
            !IdFilter::any_matches(&[], s80),
            "empty set accepts nothing"
        );
        assert!(IdFilter::any_matches(
            &[exact, block],
            CanId::Standard(0x12F)
        ));
        let ext = IdFilter::exact(CanId::Extended(0x1ABC_DEF0));
        assert!(ext.matches(CanId::Extended(0x1ABC_DEF0)));
        assert!(!ext.matches(CanId::Extended(0x1ABC_DEF1)));
    }
}

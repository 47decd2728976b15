//! Bus (controller) state: error-active, error-passive, bus-off, with the error counters, and
//! the decoding of Linux CAN error frames (`linux/can/error.h`) into that state.

/// The fault confinement state of the CAN controller (ISO 11898-1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BusState {
    /// Normal operation: both error counters below 128.
    #[default]
    ErrorActive,
    /// An error counter reached 128: the node still takes part, with passive error flags.
    ErrorPassive,
    /// The transmit error counter passed 255 (or the connection to the bus is lost):
    /// the node takes no part in bus traffic until it recovers.
    BusOff,
}

/// The state of a bus handle plus its counters, as returned by
/// [`CanBus::status`](crate::CanBus::status).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusStatus {
    /// The fault confinement state.
    pub state: BusState,
    /// True once a warning level (an error counter at 96 or more) was reported and no recovery
    /// to error-active since.
    pub warning: bool,
    /// Transmit error counter, as last reported by the controller (0 if never reported).
    pub tx_error_counter: u8,
    /// Receive error counter, as last reported by the controller (0 if never reported).
    pub rx_error_counter: u8,
    /// Error frames (or error reports) received so far.
    pub error_frames: u64,
    /// How often the bus went off.
    pub bus_off_events: u64,
    /// Frames lost because this handle's receive queue (or the controller's) was full.
    pub rx_overflows: u64,
    /// Frames handed out by `recv`/`try_recv`.
    pub rx_frames: u64,
    /// Frames accepted by `send`/`try_send`.
    pub tx_frames: u64,
    /// True once the connection to the bus was lost (a TCP peer gone): `state` is then
    /// `BusOff` for good. A lockstep driver reads it as the simulator having gone.
    pub connection_lost: bool,
}

/// Error class bits of a Linux CAN error frame id (`linux/can/error.h`).
pub mod err {
    /// TX timeout (by netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x0001;
    /// Lost arbitration (data\[0\]).
    pub const LOSTARB: u32 = 0x0002;
    /// Controller problems (data\[1\]).
    pub const CRTL: u32 = 0x0004;
    /// Protocol violations (data\[2\], data\[3\]).
    pub const PROT: u32 = 0x0008;
    /// Transceiver status (data\[4\]).
    pub const TRX: u32 = 0x0010;
    /// Received no ACK on transmission.
    pub const ACK: u32 = 0x0020;
    /// Bus off.
    pub const BUSOFF: u32 = 0x0040;
    /// Bus error (may flood!).
    pub const BUSERROR: u32 = 0x0080;
    /// Controller restarted.
    pub const RESTARTED: u32 = 0x0100;
    /// TX error counter (data\[6\]) and RX error counter (data\[7\]) are valid.
    pub const CNT: u32 = 0x0200;
    /// data\[1\]: RX buffer overflow.
    pub const CRTL_RX_OVERFLOW: u8 = 0x01;
    /// data\[1\]: TX buffer overflow.
    pub const CRTL_TX_OVERFLOW: u8 = 0x02;
    /// data\[1\]: reached warning level for RX errors.
    pub const CRTL_RX_WARNING: u8 = 0x04;
    /// data\[1\]: reached warning level for TX errors.
    pub const CRTL_TX_WARNING: u8 = 0x08;
    /// data\[1\]: reached error passive status RX.
    pub const CRTL_RX_PASSIVE: u8 = 0x10;
    /// data\[1\]: reached error passive status TX.
    pub const CRTL_TX_PASSIVE: u8 = 0x20;
    /// data\[1\]: recovered to error active state.
    pub const CRTL_ACTIVE: u8 = 0x40;
}

/// Tracks [`BusStatus`] from error reports. Pure logic, shared by every transport.
#[derive(Debug, Clone, Copy, Default)]
pub struct BusStateTracker {
    status: BusStatus,
}

impl BusStateTracker {
    /// A tracker in the error-active state with all counters zero.
    pub fn new() -> Self {
        BusStateTracker::default()
    }

    /// The current status.
    pub fn status(&self) -> BusStatus {
        self.status
    }

    /// Mutable access to the plain counters (rx/tx frames, overflows).
    pub fn status_mut(&mut self) -> &mut BusStatus {
        &mut self.status
    }

    /// Apply one Linux error frame: `class` is the error class (the frame id without
    /// `CAN_ERR_FLAG`), `data` its eight data bytes (zeros when unknown).
    pub fn apply_error_frame(&mut self, class: u32, data: &[u8; 8]) {
        let s = &mut self.status;
        s.error_frames = s.error_frames.saturating_add(1);
        if class & err::CNT != 0 {
            s.tx_error_counter = data[6];
            s.rx_error_counter = data[7];
            if s.state != BusState::BusOff {
                if data[6] >= 128 || data[7] >= 128 {
                    s.state = BusState::ErrorPassive;
                } else {
                    s.state = BusState::ErrorActive;
                    s.warning = data[6] >= 96 || data[7] >= 96;
                }
            }
        }
        if class & err::CRTL != 0 {
            let c = data[1];
            if c & (err::CRTL_RX_WARNING | err::CRTL_TX_WARNING) != 0 {
                s.warning = true;
            }
            if c & (err::CRTL_RX_PASSIVE | err::CRTL_TX_PASSIVE) != 0 && s.state != BusState::BusOff
            {
                s.state = BusState::ErrorPassive;
            }
            if c & err::CRTL_ACTIVE != 0 && s.state != BusState::BusOff {
                s.state = BusState::ErrorActive;
                s.warning = false;
            }
            if c & err::CRTL_RX_OVERFLOW != 0 {
                s.rx_overflows = s.rx_overflows.saturating_add(1);
            }
        }
        if class & err::RESTARTED != 0 {
            s.state = BusState::ErrorActive;
            s.warning = false;
            s.tx_error_counter = 0;
            s.rx_error_counter = 0;
        }
        if class & err::BUSOFF != 0 {
            if s.state != BusState::BusOff {
                s.bus_off_events = s.bus_off_events.saturating_add(1);
            }
            s.state = BusState::BusOff;
        }
    }

    /// The connection to the bus is lost (TCP peer gone, interface down): reported as bus-off.
    pub fn connection_lost(&mut self) {
        if self.status.state != BusState::BusOff {
            self.status.bus_off_events = self.status.bus_off_events.saturating_add(1);
        }
        self.status.state = BusState::BusOff;
        self.status.connection_lost = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_frames_drive_the_state() {
        let mut t = BusStateTracker::new();
        assert_eq!(t.status().state, BusState::ErrorActive);
        t.apply_error_frame(err::CRTL, &[0, err::CRTL_TX_WARNING, 0, 0, 0, 0, 0, 0]);
        assert!(t.status().warning);
        assert_eq!(t.status().state, BusState::ErrorActive);
        t.apply_error_frame(
            err::CRTL | err::CNT,
            &[0, err::CRTL_TX_PASSIVE, 0, 0, 0, 0, 130, 4],
        );
        assert_eq!(t.status().state, BusState::ErrorPassive);
        assert_eq!(t.status().tx_error_counter, 130);
        assert_eq!(t.status().rx_error_counter, 4);
        t.apply_error_frame(err::BUSOFF, &[0; 8]);
        assert_eq!(t.status().state, BusState::BusOff);
        assert_eq!(t.status().bus_off_events, 1);
        // a passive report while off does not leave bus-off
        t.apply_error_frame(err::CRTL, &[0, err::CRTL_RX_PASSIVE, 0, 0, 0, 0, 0, 0]);
        assert_eq!(t.status().state, BusState::BusOff);
        t.apply_error_frame(err::RESTARTED, &[0; 8]);
        assert_eq!(t.status().state, BusState::ErrorActive);
        assert_eq!(t.status().tx_error_counter, 0);
        t.apply_error_frame(err::CRTL, &[0, err::CRTL_RX_PASSIVE, 0, 0, 0, 0, 0, 0]);
        assert_eq!(t.status().state, BusState::ErrorPassive);
        t.apply_error_frame(err::CRTL, &[0, err::CRTL_ACTIVE, 0, 0, 0, 0, 0, 0]);
        assert_eq!(t.status().state, BusState::ErrorActive);
        assert_eq!(t.status().error_frames, 7);
        assert!(!t.status().connection_lost);
        t.connection_lost();
        assert_eq!(t.status().state, BusState::BusOff);
        assert!(t.status().connection_lost);
        assert_eq!(t.status().bus_off_events, 2);
    }
}

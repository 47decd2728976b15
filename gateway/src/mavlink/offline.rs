//! Telemetry without links, in any time base: for `demo --fast` (virtual time) the gateway
//! feeds each cycle's snapshot and gets the `telemetry.tlog` a real-time run with a silent
//! ground station would have written (same streams at their default rates, STATUSTEXT on every
//! state change), stamped at `epoch + t`.

use std::path::Path;

use super::interface::{FaultCode, SupState, SupervisorEvent, TelemetrySnapshot};
use super::packet_tap::{Direction, PacketTap};
use super::params::ParamTable;
use super::protocol::{Core, CoreConfig, Effect};
use super::tlog;

/// Records the telemetry of a run into tlog bytes.
pub struct TlogRecorder {
    core: Core,
    epoch_us: u64,
    last: (SupState, FaultCode),
    bytes: Vec<u8>,
    fx: Vec<Effect>,
    tap: Option<PacketTap>,
}

impl TlogRecorder {
    /// A recorder whose time 0 is `epoch_us` (µs since the Unix epoch, e.g.
    /// [`tlog::unix_micros`] at the start of the run).
    pub fn new(cfg: CoreConfig, params: ParamTable, epoch_us: u64) -> TlogRecorder {
        TlogRecorder {
            core: Core::new(cfg, params, None),
            epoch_us,
            last: (SupState::Init, FaultCode::None),
            bytes: Vec::new(),
            fx: Vec::with_capacity(32),
            tap: None,
        }
    }

    /// Every packet also to `tap`, at its gateway time (the run's clock).
    pub fn set_tap(&mut self, tap: PacketTap) {
        self.tap = Some(tap);
    }

    /// One cycle at gateway time `snap.time`. Call every cycle (or every N-th: streams are
    /// due by time, state changes are seen at the granularity of the calls).
    pub fn cycle(&mut self, snap: &TelemetrySnapshot) {
        let now = (snap.state, snap.fault);
        if now != self.last {
            let ev = SupervisorEvent {
                time: snap.time,
                from: self.last.0,
                to: snap.state,
                fault: snap.fault,
            };
            self.last = now;
            self.core.on_event(&ev, &mut self.fx);
        }
        self.core.tick(snap.time, snap, &mut self.fx);
        let t = self.epoch_us + snap.time.as_micros() as u64;
        for e in self.fx.drain(..) {
            if let Effect::Send(frame) = e {
                tlog::record(&mut self.bytes, t, &frame);
                if let Some(tap) = &self.tap {
                    tap.record_at(snap.time, Direction::ToGcs, &frame);
                }
            }
        }
    }

    /// The tlog so far.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Write the tlog to `path`.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, &self.bytes)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::mavlink::FrameParser;
    use std::time::Duration;

    #[test]
    fn ten_virtual_seconds_hold_the_default_streams() {
        let mut r = TlogRecorder::new(CoreConfig::default(), ParamTable::default(), 1_000_000);
        let mut s = TelemetrySnapshot::default();
        for i in 0..5000u64 {
            s.time = Duration::from_millis(2 * i);
            s.state = if i < 100 {
                SupState::Init
            } else {
                SupState::Armed
            };
            r.cycle(&s);
        }
        let b = r.bytes();
        let (mut pos, mut ids, mut last_t) = (0usize, Vec::new(), 0u64);
        while pos + 8 < b.len() {
            let t = u64::from_be_bytes(b[pos..pos + 8].try_into().unwrap());
            assert!(t >= last_t && (1_000_000..11_000_000).contains(&t));
            last_t = t;
            let len = usize::from(b[pos + 9]) + 12;
            let mut p = FrameParser::default();
            p.push(&b[pos + 8..pos + 8 + len]);
            ids.push(p.next_frame().expect("whole frame").message_id());
            pos += 8 + len;
        }
        assert_eq!(pos, b.len(), "records tile the file");
        let n = |id| ids.iter().filter(|x| **x == id).count();
        assert_eq!(n(0), 10, "HEARTBEAT 1 Hz over 10 s");
        assert_eq!(n(30), 100, "ATTITUDE 10 Hz over 10 s");
        assert_eq!(n(253), 1, "one STATUSTEXT: INIT -> ARMED");
    }
}

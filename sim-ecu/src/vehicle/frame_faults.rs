//! The scenario's frame faults (silence, stuck values, bad CRC, counter jumps, delays) applied
//! as each frame is built and queued.

use std::time::Duration;

use super::messages::TxMessage;
use super::{EmittedFrame, Vehicle, VehicleError, secs_to_ns};
use crate::scenario::{Fault, FaultKind, Node};

/// A scenario fault with its window in scenario time.
#[derive(Debug, Clone, Copy)]
pub(super) struct ScheduledFault {
    pub(super) fault: Fault,
    pub(super) start_ns: u64,
    pub(super) end_ns: u64,
    pub(super) hit: bool,
}

impl ScheduledFault {
    /// Whether the fault applies to a frame (or plant step) at `t_ns`.
    pub(super) fn applies(&self, t_ns: u64) -> bool {
        t_ns >= self.start_ns && (t_ns < self.end_ns || (self.fault.duration == 0.0 && !self.hit))
    }
}

impl Vehicle {
    /// Builds, faults and queues message `i`'s frame for `slot`.
    pub(super) fn emit(&mut self, i: usize, slot: u64) -> Result<(), VehicleError> {
        self.measure(i, slot);
        let node = self.tx[i].node;
        // A fault of any node whose part the message carries hits the frame (a silent right
        // motor silences a status frame shared by both wheels).
        let carries = |n: Node, m: &TxMessage| m.payloads.iter().any(|p| p.node() == n);
        let scenario_slot = self.scenario_ns(slot);
        let holding = self.holding;
        let mut silence = false;
        let mut stuck = false;
        let mut bad_crc = false;
        let mut jump = None;
        let mut delay_ns = 0u64;
        let m = &self.tx[i];
        for f in &mut self.faults {
            if holding || !carries(f.fault.node(), m) || !f.applies(scenario_slot) {
                continue;
            }
            match f.fault.kind {
                FaultKind::ImuSilence | FaultKind::WheelSilence => silence = true,
                FaultKind::StuckImu => stuck = true,
                FaultKind::BadCrc => bad_crc = true,
                FaultKind::CounterJump => jump = Some(f.fault.jump.unwrap_or(4)),
                FaultKind::FrameDelay => {
                    delay_ns = delay_ns.max(secs_to_ns(f.fault.delay_s.unwrap_or(0.0)));
                }
                FaultKind::MotorFault => continue,
            }
            f.hit = true;
        }
        let m = &mut self.tx[i];
        if stuck {
            if m.frozen.is_none() {
                m.frozen = Some(m.values.clone());
            }
        } else {
            m.frozen = None;
        }
        if silence {
            self.stats.frames_silenced += 1;
            return Ok(());
        }
        let values = m.frozen.as_deref().unwrap_or(&m.values);
        let mut frame = m.codec.encode(values).map_err(|e| VehicleError::Encode {
            message: m.codec.name().to_string(),
            reason: e.to_string(),
        })?;
        // A counter jump or a bad CRC needs the message's E2E fields: a message without E2E
        // has neither, and its frames go out as encoded.
        let e2e = m
            .sender
            .layout()
            .map(|l| (l.counter_max(), l.checksum_byte()));
        if let (Some(j), Some((counter_max, _))) = (jump, e2e) {
            // The counter this frame carries: last sent + j, modulo the counter's range (15
            // for 0..=14, 256 for Profile 5's). Computed in u16 so any `jump` of a Scenario
            // built in code (not validated like a file's 2..=14) cannot overflow.
            let range = u16::from(counter_max) + 1;
            let next = u16::from(m.sender.next_counter());
            m.sender
                .set_next_counter(((next + u16::from(j) + range - 1) % range) as u8);
        }
        m.sender
            .protect(&mut frame)
            .map_err(|e| VehicleError::Encode {
                message: m.codec.name().to_string(),
                reason: e.to_string(),
            })?;
        if let (true, Some((_, b))) = (bad_crc, e2e)
            && let Some(x) = frame.data_mut().get_mut(b)
        {
            *x ^= 0xFF;
        }
        let release = slot.saturating_add(delay_ns).max(m.last_release_ns);
        m.last_release_ns = release;
        self.seq += 1;
        self.pending_frames.insert(
            (release, self.seq),
            EmittedFrame {
                at: Duration::from_nanos(release),
                frame,
                node,
            },
        );
        Ok(())
    }
}

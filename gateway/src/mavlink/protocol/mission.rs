//! The mission protocol for a vehicle that holds no plan: every list (mission, geofence, rally)
//! is empty, and says so at once, so a ground station's plan download ends on its first answer
//! instead of on its retries and timeouts.
//!
//! - `MISSION_REQUEST_LIST` (mission, fence or rally) → `MISSION_COUNT` 0 of that type (the
//!   download is complete; the ground station's `MISSION_ACK` after it is taken and ignored).
//!   Any other `mission_type` → `MISSION_ACK` `MAV_MISSION_UNSUPPORTED`.
//! - `MISSION_COUNT` n > 0 (an upload) → `MISSION_ACK` `MAV_MISSION_UNSUPPORTED`: the gateway
//!   does not store or fly plans. n = 0 and `MISSION_CLEAR_ALL` → `MISSION_ACK` `ACCEPTED`:
//!   the vehicle's plan is the empty one they ask for (nothing is stored, nothing changes).
//!   With a signing key, unsigned uploads and clears get `MAV_MISSION_DENIED`.
//! - `MISSION_REQUEST_INT` / `MISSION_REQUEST` of any item → `MISSION_ACK`
//!   `MAV_MISSION_INVALID_SEQUENCE` (there is no item).
//!
//! The frames are read and written as raw payloads: the `mavlink` crate is built without the
//! MAVLink 2 extension fields, and the protocol needs `mission_type` (an answer of the wrong
//! type is ignored by the ground station, which then times out).

use mavlink::MAVLinkMessageRaw;

use super::{Core, Effect};

/// MISSION_REQUEST (deprecated, still sent by older ground stations).
const MISSION_REQUEST: u32 = 40;
/// MISSION_REQUEST_LIST.
const MISSION_REQUEST_LIST: u32 = 43;
/// MISSION_COUNT.
const MISSION_COUNT: u32 = 44;
/// MISSION_CLEAR_ALL.
const MISSION_CLEAR_ALL: u32 = 45;
/// MISSION_ACK.
const MISSION_ACK: u32 = 47;
/// MISSION_REQUEST_INT.
const MISSION_REQUEST_INT: u32 = 51;

/// MAV_MISSION_RESULT values used here.
const MAV_MISSION_ACCEPTED: u8 = 0;
const MAV_MISSION_UNSUPPORTED: u8 = 3;
const MAV_MISSION_INVALID_SEQUENCE: u8 = 13;
const MAV_MISSION_DENIED: u8 = 14;

/// MAV_MISSION_TYPE: mission (0), fence (1), rally (2) are lists; 255 (ALL) only clears.
const MAV_MISSION_TYPE_ALL: u8 = 255;

/// Whether `id` is a mission-protocol message this module answers (or takes).
pub(super) fn is_mission_message(id: u32) -> bool {
    matches!(
        id,
        MISSION_REQUEST
            | MISSION_REQUEST_LIST
            | MISSION_COUNT
            | MISSION_CLEAR_ALL
            | MISSION_ACK
            | MISSION_REQUEST_INT
    )
}

impl Core {
    /// A CRC-valid mission-protocol frame (`is_mission_message`). `authentic`: signed with our
    /// key, or no key configured.
    pub(super) fn mission(
        &mut self,
        raw: &MAVLinkMessageRaw,
        authentic: bool,
        out: &mut Vec<Effect>,
    ) {
        // Missing bytes are zeros (MAVLink 2 trims trailing zeros; MAVLink 1 has no
        // extensions, so mission_type reads 0 = mission there, as the protocol says).
        let mut p = [0u8; 16];
        let n = raw.payload().len().min(p.len());
        p[..n].copy_from_slice(&raw.payload()[..n]);
        let id = raw.message_id();
        // (target system, target component, mission_type) by message layout.
        let (ts, tc, mission_type) = match id {
            MISSION_REQUEST_LIST | MISSION_CLEAR_ALL => (p[0], p[1], p[2]),
            MISSION_COUNT | MISSION_REQUEST | MISSION_REQUEST_INT => (p[2], p[3], p[4]),
            MISSION_ACK => (p[0], p[1], p[3]),
            _ => return,
        };
        if !self.for_us(ts, tc) {
            return;
        }
        let (gcs_sys, gcs_comp) = (raw.system_id() as u8, raw.component_id());
        let list = mission_type <= 2;
        match id {
            MISSION_REQUEST_LIST if list => {
                self.stats.mission_answers += 1;
                self.stats.tx_frames += 1;
                // count 0, target, mission_type, opaque_id 0 (no plan: nothing to identify).
                let payload = [0, 0, gcs_sys, gcs_comp, mission_type, 0, 0, 0, 0];
                out.push(Effect::Send(
                    self.codec.encode_payload(MISSION_COUNT, &payload),
                ));
            }
            MISSION_REQUEST_LIST => {
                self.mission_ack(
                    gcs_sys,
                    gcs_comp,
                    MAV_MISSION_UNSUPPORTED,
                    mission_type,
                    out,
                );
            }
            MISSION_COUNT | MISSION_CLEAR_ALL => {
                let count = u16::from_le_bytes([p[0], p[1]]);
                let clears = id == MISSION_CLEAR_ALL || count == 0;
                let known =
                    list || (id == MISSION_CLEAR_ALL && mission_type == MAV_MISSION_TYPE_ALL);
                let result = if !authentic {
                    self.stats.rx_unsigned_refused += 1;
                    MAV_MISSION_DENIED
                } else if clears && known {
                    MAV_MISSION_ACCEPTED
                } else {
                    MAV_MISSION_UNSUPPORTED
                };
                self.mission_ack(gcs_sys, gcs_comp, result, mission_type, out);
            }
            MISSION_REQUEST | MISSION_REQUEST_INT => {
                self.mission_ack(
                    gcs_sys,
                    gcs_comp,
                    MAV_MISSION_INVALID_SEQUENCE,
                    mission_type,
                    out,
                );
            }
            _ => {} // MISSION_ACK: the end of a download of an empty list; nothing to do.
        }
    }

    fn mission_ack(
        &mut self,
        gcs_sys: u8,
        gcs_comp: u8,
        result: u8,
        mission_type: u8,
        out: &mut Vec<Effect>,
    ) {
        self.stats.mission_answers += 1;
        self.stats.tx_frames += 1;
        let payload = [gcs_sys, gcs_comp, result, mission_type, 0, 0, 0, 0];
        out.push(Effect::Send(
            self.codec.encode_payload(MISSION_ACK, &payload),
        ));
    }
}

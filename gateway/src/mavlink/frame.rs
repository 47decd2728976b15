//! Bytes <-> MAVLink frames: an incremental parser for any chunking of the input (datagrams,
//! stream reads), the encoder (sequence numbers, MAVLink 2 signing), and the signing key file.

use std::collections::VecDeque;
use std::io::Read;
use std::path::{Path, PathBuf};

use mavlink::dialects::common::MavMessage;
use mavlink::{
    MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkReader, MavlinkVersion, Message,
    SigningConfig, SigningData,
};

/// Input bytes waiting for the reader (a `Read` that reports end-of-data when empty; the
/// reader keeps any partial frame and resumes when more bytes are pushed).
#[derive(Default)]
struct Chunks(VecDeque<u8>);

impl Read for Chunks {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let (a, _) = self.0.as_slices();
        let n = a.len().min(buf.len());
        buf[..n].copy_from_slice(&a[..n]);
        self.0.drain(..n);
        Ok(n)
    }
}

/// Incremental frame parser (MAVLink 1 and 2, CRC-checked; garbage is skipped).
pub struct FrameParser {
    reader: MavlinkReader<Chunks>,
}

impl Default for FrameParser {
    fn default() -> Self {
        FrameParser {
            reader: MavlinkReader::with_capacity(2048, Chunks::default()),
        }
    }
}

/// Cap on bytes buffered before parsing (a peer cannot make the parser hold more).
const MAX_PENDING: usize = 64 * 1024;

impl FrameParser {
    /// Append received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        let q = &mut self.reader.get_mut().0;
        if q.len() + bytes.len() > MAX_PENDING {
            q.clear();
        }
        q.extend(bytes);
    }

    /// The next complete, CRC-valid frame, if the pushed bytes hold one.
    pub fn next_frame(&mut self) -> Option<MAVLinkMessageRaw> {
        self.reader.read_any_raw_message::<MavMessage>().ok()
    }
}

/// The full bytes of a raw frame (header, payload, CRC, signature if any).
pub fn raw_bytes(raw: &MAVLinkMessageRaw) -> &[u8] {
    match raw {
        MAVLinkMessageRaw::V1(m) => m.raw_bytes(),
        MAVLinkMessageRaw::V2(m) => m.raw_bytes(),
    }
}

/// MAVLink 2 `incompat_flags` bit of a signed frame.
const IFLAG_SIGNED: u8 = 0x01;

/// Whether a received frame is signed, and with what result.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signature {
    /// No signature (MAVLink 1, or MAVLink 2 without the signed flag).
    Unsigned,
    /// Signed with our key, timestamp newer than the last from that stream.
    Valid,
    /// Signed, but not with our key, or replayed (old timestamp).
    Invalid,
    /// Signed, and we have no key to check it with.
    Unchecked,
}

/// A 32-byte MAVLink 2 signing secret (never printed).
#[derive(Clone)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

/// A key file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("signing key file {}: {reason}", path.display())]
pub struct KeyFileError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong (never contains key material).
    pub reason: String,
}

impl SigningKey {
    /// A key from its 32 bytes.
    pub fn from_bytes(bytes: [u8; 32]) -> SigningKey {
        SigningKey(bytes)
    }

    /// Read a key file: 64 hexadecimal digits (whitespace around them ignored), the secret that
    /// pymavlink's `setup_signing` and MAVProxy's `signing key` take as 32 bytes. A file readable
    /// by group or others is accepted with a warning.
    pub fn from_file(path: &Path) -> Result<SigningKey, KeyFileError> {
        let bad = |reason: String| KeyFileError {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        let hex = text.trim();
        if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad(format!(
                "expected 64 hexadecimal digits (32 bytes), found {} characters",
                hex.len()
            )));
        }
        let mut key = [0u8; 32];
        for (i, k) in key.iter_mut().enumerate() {
            *k = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|e| bad(e.to_string()))?;
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            if let Ok(m) = std::fs::metadata(path)
                && m.permissions().mode() & 0o077 != 0
            {
                tracing::warn!(file = %path.display(), "signing key file is readable by others: chmod 600 it");
            }
        }
        Ok(SigningKey(key))
    }
}

/// Builds outgoing frames (one sequence counter for every link, as a router would see one
/// vehicle) and checks incoming signatures.
pub struct FrameCodec {
    header: MavHeader,
    signing: Option<SigningData>,
}

impl FrameCodec {
    /// Frames from `system_id`, component 1 (MAV_COMP_ID_AUTOPILOT1), signed when `key` is set.
    pub fn new(system_id: u8, key: Option<&SigningKey>) -> FrameCodec {
        FrameCodec {
            header: MavHeader {
                system_id: u32::from(system_id),
                component_id: 1,
                sequence: 0,
            },
            // allow_unsigned = true: the codec reports `Unsigned`, the caller decides per message.
            signing: key.map(|k| SigningData::from_config(SigningConfig::new(k.0, 0, true, true))),
        }
    }

    /// Whether outgoing frames are signed (a key is configured).
    pub fn signing(&self) -> bool {
        self.signing.is_some()
    }

    /// Serialise one message as a MAVLink 2 frame.
    pub fn encode(&mut self, msg: &MavMessage) -> Vec<u8> {
        let mut out = Vec::with_capacity(64);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg_signed(&mut out, self.header, msg, self.signing.as_ref());
        self.header.sequence = self.header.sequence.wrapping_add(1);
        out
    }

    /// COMMAND_ACK for a command id the dialect does not know (so `MavCmd` cannot hold it).
    pub fn encode_unknown_command_ack(&mut self, command: u16, result: u8) -> Vec<u8> {
        let c = command.to_le_bytes();
        self.encode_payload(77, &[c[0], c[1], result])
    }

    /// A MAVLink 2 frame of message `id` with this payload in wire order, for fields the
    /// dialect's structs do not carry (the crate is built without the MAVLink 2 extension
    /// fields, and the mission protocol needs `mission_type`). Trailing zero bytes are trimmed
    /// (MAVLink 2 truncation, one byte kept); the CRC uses the dialect's CRC_EXTRA for `id`.
    pub fn encode_payload(&mut self, id: u32, payload: &[u8]) -> Vec<u8> {
        const HLEN: usize = 10; // STX + 9-byte header
        let mut len = payload.len().min(255);
        while len > 1 && payload[len - 1] == 0 {
            len -= 1;
        }
        let mut raw = MAVLinkV2MessageRaw::new();
        let buf = raw.as_mut_slice();
        let id_bytes = id.to_le_bytes();
        buf[..HLEN].copy_from_slice(&[
            mavlink::MAV_STX_V2,
            len as u8,
            if self.signing.is_some() {
                IFLAG_SIGNED
            } else {
                0
            },
            0,
            self.header.sequence,
            self.header.system_id as u8,
            self.header.component_id,
            id_bytes[0],
            id_bytes[1],
            id_bytes[2],
        ]);
        buf[HLEN..HLEN + len].copy_from_slice(&payload[..len]);
        let crc = mavlink::calculate_crc(&buf[1..HLEN + len], MavMessage::extra_crc(id));
        buf[HLEN + len..HLEN + len + 2].copy_from_slice(&crc.to_le_bytes());
        if let Some(s) = &self.signing {
            s.sign_message(&mut raw);
        }
        self.header.sequence = self.header.sequence.wrapping_add(1);
        raw.raw_bytes().to_vec()
    }

    /// Check a received frame's signature.
    pub fn verify(&self, raw: &MAVLinkMessageRaw) -> Signature {
        let MAVLinkMessageRaw::V2(m) = raw else {
            return Signature::Unsigned;
        };
        if m.incompatibility_flags() & IFLAG_SIGNED == 0 {
            return Signature::Unsigned;
        }
        match &self.signing {
            None => Signature::Unchecked,
            Some(s) if s.verify_signature(m) => Signature::Valid,
            Some(_) => Signature::Invalid,
        }
    }
}

/// Decode a raw frame's payload.
pub fn decode(raw: &MAVLinkMessageRaw) -> Result<MavMessage, mavlink::error::ParserError> {
    MavMessage::parse(raw.version(), raw.message_id(), raw.payload())
}

/// The version of a raw frame.
pub fn version(raw: &MAVLinkMessageRaw) -> MavlinkVersion {
    raw.version()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage};

    #[test]
    fn parser_resumes_across_chunks_and_skips_garbage() {
        let mut codec = FrameCodec::new(1, None);
        let f = codec.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let mut p = FrameParser::default();
        p.push(&[0x00, 0x55, 0xFD, 0x01]);
        assert!(p.next_frame().is_none());
        p.push(&f[..5]);
        assert!(p.next_frame().is_none());
        p.push(&f[5..]);
        let raw = p.next_frame().expect("one frame");
        assert_eq!(raw.message_id(), 0);
        assert_eq!(raw_bytes(&raw), &f[..]);
        assert!(p.next_frame().is_none());
        // A fake header announcing a long payload hides a real frame only until enough bytes
        // arrived to refute it (a stream parser cannot know earlier).
        p.push(&[0xFD, 0xF0, 0x00, 0x00]);
        p.push(&f);
        assert!(p.next_frame().is_none());
        p.push(&[0u8; 300]);
        assert_eq!(p.next_frame().map(|r| r.message_id()), Some(0));
    }

    #[test]
    fn signing_round_trip_and_rejects_other_keys() {
        let key = SigningKey::from_bytes([7; 32]);
        let mut tx = FrameCodec::new(1, Some(&key));
        let rx = FrameCodec::new(1, Some(&key));
        let other = FrameCodec::new(1, Some(&SigningKey::from_bytes([8; 32])));
        let plain = FrameCodec::new(1, None);
        let f = tx.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let mut p = FrameParser::default();
        p.push(&f);
        let raw = p.next_frame().unwrap();
        assert_eq!(rx.verify(&raw), Signature::Valid);
        assert_eq!(rx.verify(&raw), Signature::Invalid, "replay is refused");
        assert_eq!(other.verify(&raw), Signature::Invalid);
        assert_eq!(plain.verify(&raw), Signature::Unchecked);
        let mut u = FrameCodec::new(1, None);
        p.push(&u.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        assert_eq!(rx.verify(&p.next_frame().unwrap()), Signature::Unsigned);
    }

    #[test]
    fn unknown_command_ack_is_a_valid_frame() {
        for key in [None, Some(SigningKey::from_bytes([1; 32]))] {
            let mut c = FrameCodec::new(1, key.as_ref());
            let f = c.encode_unknown_command_ack(31_999, 3);
            let mut p = FrameParser::default();
            p.push(&f);
            let raw = p.next_frame().expect("CRC valid");
            assert_eq!(raw.message_id(), 77);
            assert_eq!(&raw.payload()[..3], &[0xFF, 0x7C, 3]);
            if key.is_some() {
                let rx = FrameCodec::new(1, key.as_ref());
                assert_eq!(rx.verify(&raw), Signature::Valid);
            }
        }
    }

    #[test]
    fn raw_payload_frames_keep_extension_bytes_and_trim_trailing_zeros() {
        for key in [None, Some(SigningKey::from_bytes([2; 32]))] {
            let mut c = FrameCodec::new(9, key.as_ref());
            // MISSION_COUNT: count 0, target 255/190, mission_type 2, opaque_id 0.
            let f = c.encode_payload(44, &[0, 0, 255, 190, 2, 0, 0, 0, 0]);
            let mut p = FrameParser::default();
            p.push(&f);
            let raw = p
                .next_frame()
                .expect("CRC valid with the dialect's CRC_EXTRA");
            assert_eq!(
                (raw.message_id(), raw.system_id(), raw.component_id()),
                (44, 9, 1)
            );
            assert_eq!(raw.payload(), &[0, 0, 255, 190, 2]);
            let MavMessage::MISSION_COUNT(m) = decode(&raw).expect("decodes") else {
                panic!("MISSION_COUNT")
            };
            assert_eq!(
                (m.count, m.target_system, m.target_component),
                (0, 255, 190)
            );
            if key.is_some() {
                let rx = FrameCodec::new(9, key.as_ref());
                assert_eq!(rx.verify(&raw), Signature::Valid);
            }
            let raw2 = {
                let mut p = FrameParser::default();
                p.push(&c.encode_payload(44, &[0; 9]));
                p.next_frame().expect("all-zero payload")
            };
            assert_eq!(raw2.payload(), &[0], "one byte kept");
        }
    }

    #[test]
    fn key_file_errors_never_show_the_key() {
        let dir = std::env::temp_dir().join(format!("wipcar-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("k");
        std::fs::write(&p, "abcd").unwrap();
        let e = SigningKey::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("64 hexadecimal") && !e.contains("abcd"), "{e}");
        std::fs::write(&p, format!("{}\n", "0f".repeat(32))).unwrap();
        let k = SigningKey::from_file(&p).unwrap();
        assert_eq!(k.0, [0x0f; 32]);
        assert_eq!(format!("{k:?}"), "SigningKey(<redacted>)");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

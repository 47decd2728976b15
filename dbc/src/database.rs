//! The loaded DBC: every message's compiled codec, looked up by name or id.

use std::collections::HashMap;
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::codec::MessageCodec;
use crate::error::{DecodeError, LoadError, LookupError};
use crate::frame::{CanFrame, CanId};

/// A DBC compiled into codecs. Cheap to clone (clones share codecs and counters).
///
/// ```
/// # fn main() -> Result<(), wipcar_dbc::Error> {
/// let db = wipcar_dbc::Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/wipcar.dbc"))?;
/// let imu = db.message("IMU_TILT")?;
/// assert_eq!(imu.id(), wipcar_dbc::CanId::Standard(0x080));
/// assert_eq!(imu.cycle_time(), Some(std::time::Duration::from_millis(2)));
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct Database {
    pub(crate) origin: Arc<str>,
    pub(crate) version: String,
    pub(crate) comment: Option<String>,
    pub(crate) nodes: Vec<String>,
    pub(crate) messages: Vec<MessageCodec>,
    pub(crate) by_name: HashMap<String, usize>,
    pub(crate) by_id: HashMap<CanId, usize>,
    pub(crate) unknown_ids: Arc<AtomicU64>,
}

impl Database {
    /// Loads and compiles a DBC file. UTF-8 is expected; other bytes are read as Latin-1
    /// (DBC editors often write CP1252), with a warning.
    pub fn from_path(path: impl AsRef<Path>) -> Result<Self, LoadError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| LoadError::Io {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        let text = match String::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => {
                tracing::warn!(path = %path.display(), "DBC is not UTF-8, reading it as Latin-1");
                e.into_bytes().iter().map(|&b| char::from(b)).collect()
            }
        };
        crate::load::compile(&text, &path.display().to_string())
    }

    /// Compiles DBC text; errors name the origin `<string>`.
    #[allow(clippy::should_implement_trait)] // also implemented; this one needs no import
    pub fn from_str(text: &str) -> Result<Self, LoadError> {
        crate::load::compile(text, "<string>")
    }

    /// Compiles DBC text; errors name `origin` (e.g. a file name) and the line.
    pub fn from_str_with_origin(text: &str, origin: &str) -> Result<Self, LoadError> {
        crate::load::compile(text, origin)
    }

    /// Where the DBC came from (path or `<string>`).
    pub fn origin(&self) -> &str {
        &self.origin
    }
    /// The `VERSION` string.
    pub fn version(&self) -> &str {
        &self.version
    }
    /// The database comment (`CM_ "..."`).
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }
    /// The nodes (`BU_`).
    pub fn nodes(&self) -> &[String] {
        &self.nodes
    }
    /// Every message, in DBC order.
    pub fn messages(&self) -> &[MessageCodec] {
        &self.messages
    }

    /// A message by name. Look it up once at start-up and keep the codec (or its index).
    pub fn message(&self, name: &str) -> Result<&MessageCodec, LookupError> {
        self.message_index(name).map(|i| &self.messages[i])
    }
    /// The index of a message by name (into [`messages`](Self::messages)).
    pub fn message_index(&self, name: &str) -> Result<usize, LookupError> {
        self.by_name
            .get(name)
            .copied()
            .ok_or_else(|| LookupError::UnknownMessage(name.to_owned()))
    }
    /// Sets how message `name` is protected, in place of its `E2EProfile` and `E2EDataID`
    /// attributes: `profile` is a profile name ([`crate::E2eProfile::ALL`]) or
    /// [`crate::NO_E2E`]; `data_id`, when given, replaces the Data ID. Codecs taken from the
    /// database afterwards, and so the senders and receivers built from them, follow it;
    /// clones taken before keep what they had. Fails, leaving the message as it was, when
    /// there is no such message or its signals do not fit the profile (the error names the
    /// message and the reason).
    pub fn set_e2e(
        &mut self,
        name: &str,
        profile: &str,
        data_id: Option<u16>,
    ) -> Result<(), LookupError> {
        self.set_e2e_with(name, profile, data_id, None)
    }

    /// [`Database::set_e2e`], with the signals that hold the E2E fields when `fields` is given
    /// (a DBC that calls its CRC `CRC_DRIVE` and its counter `ALIVE_CNT`); an error names a
    /// signal the message lacks or one that does not fit the profile.
    pub fn set_e2e_with(
        &mut self,
        name: &str,
        profile: &str,
        data_id: Option<u16>,
        fields: Option<crate::E2eFields>,
    ) -> Result<(), LookupError> {
        let i = self.message_index(name)?;
        let canonical = crate::E2eProfile::parse_or_none(profile)
            .map(crate::E2eProfile::name_or_none)
            .map_err(|e| LookupError::NotE2e {
                message: name.to_owned(),
                reason: e.to_string(),
            })?;
        let mut codec = self.messages[i].clone();
        {
            let inner = Arc::make_mut(&mut codec.inner);
            inner.e2e_profile = Some(canonical.to_owned());
            if data_id.is_some() {
                inner.e2e_data_id = data_id;
            }
            if fields.is_some() {
                inner.e2e_fields = fields;
            }
        }
        crate::E2eLayout::protection(&codec)?;
        self.messages[i] = codec;
        Ok(())
    }

    /// The index of a message by frame id.
    pub fn index_of_id(&self, id: CanId) -> Option<usize> {
        self.by_id.get(&id).copied()
    }
    /// A message by frame id.
    pub fn message_by_id(&self, id: CanId) -> Option<&MessageCodec> {
        self.index_of_id(id).map(|i| &self.messages[i])
    }

    /// Decodes a frame of any message of the database into `out` (see
    /// [`MessageCodec::decode`]) and returns the message's index. A frame of an unknown id is
    /// an error, counted in [`unknown_id_frames`](Self::unknown_id_frames).
    pub fn decode(&self, frame: &CanFrame, out: &mut [f64]) -> Result<usize, DecodeError> {
        let Some(i) = self.index_of_id(frame.id()) else {
            self.unknown_ids.fetch_add(1, Ordering::Relaxed);
            return Err(DecodeError::UnknownId(frame.id()));
        };
        self.messages[i].decode(frame, out)?;
        Ok(i)
    }

    /// Decodes a frame given by id and data bytes (classic or CAN FD) with
    /// [`MessageCodec::decode_bytes`] (cantools' semantics) and returns the message's index.
    pub fn decode_bytes(
        &self,
        id: CanId,
        data: &[u8],
        out: &mut [f64],
    ) -> Result<usize, DecodeError> {
        let Some(i) = self.index_of_id(id) else {
            self.unknown_ids.fetch_add(1, Ordering::Relaxed);
            return Err(DecodeError::UnknownId(id));
        };
        self.messages[i].decode_bytes(data, out)?;
        Ok(i)
    }

    /// Every message's load warnings ([`MessageCodec::warnings`]), in DBC order.
    pub fn warnings(&self) -> impl Iterator<Item = &crate::LoadWarning> {
        self.messages.iter().flat_map(|m| m.warnings())
    }

    /// Frames of ids not in the DBC seen by [`decode`](Self::decode).
    pub fn unknown_id_frames(&self) -> u64 {
        self.unknown_ids.load(Ordering::Relaxed)
    }

    /// All refused frames: every codec's [`MessageCodec::decode_errors`] plus
    /// [`unknown_id_frames`](Self::unknown_id_frames).
    pub fn decode_errors(&self) -> u64 {
        self.unknown_id_frames() + self.messages.iter().map(|m| m.decode_errors()).sum::<u64>()
    }

    /// The largest signal count of any message (a buffer this long decodes every message).
    pub fn max_signal_count(&self) -> usize {
        self.messages
            .iter()
            .map(|m| m.signal_count())
            .max()
            .unwrap_or(0)
    }
}

impl FromStr for Database {
    type Err = LoadError;
    fn from_str(text: &str) -> Result<Self, LoadError> {
        crate::load::compile(text, "<string>")
    }
}

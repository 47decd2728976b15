//! wipcar-dbc: load a DBC file, compile it into checked codecs, and protect frames end to end
//! (AUTOSAR E2E Profile 1 style counter + CRC-8/SAE-J1850).
//!
//! The DBC is the single source of truth for every frame id, scaling, length and cycle time:
//! a vehicle with other ids or scalings swaps the DBC file, not the code.
//!
//! # Use
//! Look names up once at start-up, keep the codecs and indices, and decode into a buffer
//! allocated once:
//! ```
//! use std::time::Duration;
//! use wipcar_dbc::{Database, E2eCheck, E2eConfig, E2eReceiver, E2eSender, E2eState};
//! # fn main() -> Result<(), wipcar_dbc::Error> {
//! let db = Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/wipcar.dbc"))?;
//! let codec = db.message("WHEEL_L_CMD")?.clone();
//! let torque = codec.signal_index("TORQUE_REQ")?;
//! let mode = codec.signal_index("MODE")?;
//! let torque_mode = codec.signal(mode).and_then(|s| s.value_of("TORQUE")).expect("in the DBC");
//!
//! // Sender (gateway): encode physical values, then fill COUNTER and CHECKSUM.
//! let mut tx = E2eSender::new(&codec)?;
//! let mut values = codec.initial_values();
//! values[mode] = torque_mode;
//! values[torque] = 12.5;
//! let mut frame = codec.encode(&values)?;
//! tx.protect(&mut frame)?;
//!
//! // Receiver (motor): check E2E, then decode.
//! let mut rx = E2eReceiver::new(&codec, E2eConfig::default())?;
//! let mut out = vec![0.0; codec.signal_count()];
//! assert_eq!(rx.check(&frame, Duration::from_millis(2)), E2eCheck::Ok);
//! codec.decode(&frame, &mut out)?;
//! assert!((out[torque] - 12.5).abs() < 1e-9);
//! assert_eq!(rx.state(), E2eState::Init); // Valid after the next good frame
//! # Ok(()) }
//! ```
//!
//! # Supported DBC features
//! Intel and Motorola byte order, signed and unsigned integers, IEEE float and double
//! (`SIG_VALTYPE_`), factor and offset, ranges (`[0|0]` = no limit, as in cantools), value
//! tables (`VAL_`), comments, standard and extended ids, classic CAN lengths (0..=8 bytes) on the
//! hot path ([`MessageCodec::decode`] of a [`CanFrame`]), CAN FD lengths up to 64 bytes from byte
//! slices ([`MessageCodec::decode_bytes`]), simple multiplexing (one `M` multiplexor, `mN`
//! signals) and extended multiplexing (`SG_MUL_VAL_`, `mNM`) as cantools decodes it.
//!
//! What cantools loads non-strictly loads here too: overlapping signals, signals past the end
//! of the frame, CAN FD messages and extended multiplexing are [`LoadWarning`]s attached to
//! their message ([`MessageCodec::warnings`], [`Database::warnings`]), each naming the line,
//! the message and the signal, and such frames decode as cantools decodes them.
//!
//! # E2E
//! See the [`e2e`] module for the exact scheme and the receiver's state machine.
//!
//! # The vocabulary of wipcar.dbc
//! [`vocab`] names the messages and signals of `dbc/wipcar.dbc` and defines its value tables as
//! enums (supervisor state, fault code, motor state, IMU status, ...), checked against the file.

pub mod codec;
pub mod database;
pub mod e2e;
pub mod error;
pub mod frame;
mod load;
pub mod vocab;
pub mod warning;

pub use codec::{ByteOrder, MessageCodec, Multiplex, SignalCodec, ValueKind};
pub use database::Database;
pub use e2e::{
    E2eCheck, E2eConfig, E2eFields, E2eLayout, E2eMonitor, E2eProfile, E2eReceiver, E2eSender,
    E2eState, E2eStats, NO_E2E, P01DataIdMode,
};
pub use error::{DecodeError, EncodeError, Error, LoadError, LookupError};
pub use frame::{CanFrame, CanId, FD_LENGTHS, FdFlags, FrameError, MAX_FD_LEN};
pub use warning::{LoadWarning, WarningKind};

//! wipcar-drivers: the CAN bus as one trait, [`CanBus`], with three transports behind it, plus
//! typed node drivers and candump logs.
//!
//! Why one small trait: the gateway and the simulated vehicle are written once against
//! [`CanBus`] and run unchanged on SocketCAN ([`socketcan`], real time, Linux), on an
//! in-process bus ([`inproc`], real or virtual time, one process, deterministic) or over TCP
//! with the socketcand protocol ([`socketcand`], two processes on a machine without vcan, or a
//! python-can client). [`Bus`] picks the transport from an address string
//! (`"inproc"`, `"vcan0"`, `"tcp://127.0.0.1:29536"`).
//!
//! Time is injected through [`Clock`]: [`MonotonicClock`] for real time, [`VirtualClock`] for
//! lock-step runs, where `try_send`/`try_recv` let one thread drive everything without tokio.

pub mod bus;
pub mod candump;
pub mod clock;
pub mod error;
pub mod frame;
pub mod inproc;
pub mod nodes;
mod queue;
pub mod socketcan;
pub mod socketcand;
pub mod state;

pub use bus::{Bus, BusAddr, CanBus, OpenOptions};
pub use clock::{Clock, MonotonicClock, SharedClock, VirtualClock};
pub use error::Error;
pub use frame::{IdFilter, RxFrame};
pub use inproc::{InprocBus, InprocHandle};
pub use socketcan::SocketCanBus;
pub use socketcand::{SocketcandClient, SocketcandServer};
pub use state::{BusState, BusStateTracker, BusStatus};
pub use wipcar_dbc::{CanFrame, CanId};

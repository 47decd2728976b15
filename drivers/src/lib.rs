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
//! lock-step runs, where `try_send`/`try_recv` let one thread drive everything without tokio:
//!
//! ```
//! use std::time::Duration;
//! use wipcar_drivers::{CanBus, CanFrame, CanId, InprocBus, VirtualClock};
//!
//! let clock = VirtualClock::new();
//! let bus = InprocBus::new(clock.shared());
//! let (ecu, gateway) = (bus.handle(), bus.handle());
//! clock.advance(Duration::from_millis(2));
//! ecu.try_send(CanFrame::new(CanId::Standard(0x80), &[0; 8])?)?;
//! let rx = gateway.try_recv()?.expect("delivered at once");
//! assert_eq!(rx.timestamp, Duration::from_millis(2));
//! assert_eq!(ecu.try_recv()?, None); // no echo of its own frame
//! # Ok::<(), wipcar_drivers::Error>(())
//! ```
//!
//! See `docs/transports.md` for the design, [`nodes`] for the typed node drivers on the DBC and
//! [`candump`] for logs.

pub mod bus;
pub mod candump;
pub mod clock;
pub mod error;
pub mod frame;
pub mod inproc;
pub mod nodes;
pub mod pacer;
mod queue;
pub mod rt;
pub mod sim_link;
pub mod socketcan;
pub mod socketcand;
pub mod state;

pub use bus::{Bus, BusAddr, CanBus, OpenOptions};
pub use clock::{Clock, MonotonicClock, SharedClock, VirtualClock};
pub use error::Error;
pub use frame::{IdFilter, KernelStamp, RxFrame};
pub use inproc::{InprocBus, InprocHandle};
pub use socketcan::SocketCanBus;
pub use socketcand::{SocketcandClient, SocketcandServer};
pub use state::{BusState, BusStateTracker, BusStatus};
pub use wipcar_dbc::{CanFrame, CanId};

//! The socketcand protocol over TCP: a server exposing an in-process bus and a client
//! implementing [`CanBus`](crate::CanBus).

pub mod client;
pub mod proto;
pub mod server;

pub use client::SocketcandClient;
pub use proto::ProtocolError;
pub use server::SocketcandServer;

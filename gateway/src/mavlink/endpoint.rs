//! Link endpoints from strings, in the conventions of MAVProxy and mavlink-router:
//! `udpout:HOST:PORT`, `udpin:HOST:PORT`, `tcpin:HOST:PORT`, `serial:DEVICE:BAUD`.
//!
//! [`Endpoint::parse`] is the one grammar: the configuration's validation (`check`) and the
//! MAVLink service (`run`, `demo --mavlink`) both call it, so they accept the same strings.
//! MAVProxy's bare `udp:` (a listening socket there) is not taken: `udpin:` says it.

use std::fmt;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, ToSocketAddrs};

/// The default endpoint: where ground stations listen, on this machine only.
pub const DEFAULT_ENDPOINT: &str = "udpout:127.0.0.1:14550";

/// One MAVLink link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// Send to a ground station that listens at this address (and read its replies).
    UdpOut(SocketAddr),
    /// Listen on this address; reply to every peer that has sent something.
    UdpIn(SocketAddr),
    /// Accept TCP clients on this address, several at once (each gets every message).
    TcpIn(SocketAddr),
    /// A serial device (telemetry radio) at this baud rate.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        device: String,
        /// Baud rate.
        baud: u32,
    },
}

/// A malformed endpoint string.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("MAVLink endpoint `{text}`: {reason}")]
pub struct EndpointError {
    /// The string as given.
    pub text: String,
    /// What is wrong with it.
    pub reason: String,
}

fn err(text: &str, reason: impl Into<String>) -> EndpointError {
    EndpointError {
        text: text.to_string(),
        reason: reason.into(),
    }
}

fn parse_addr(text: &str, rest: &str) -> Result<SocketAddr, EndpointError> {
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| err(text, "expected HOST:PORT"))?;
    let port: u16 = port
        .parse()
        .map_err(|_| err(text, format!("port `{port}` is not a number 0..65535")))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let host = if host.is_empty() { "0.0.0.0" } else { host };
    if let Ok(ip) = host.parse::<IpAddr>() {
        return Ok(SocketAddr::new(ip, port));
    }
    (host, port)
        .to_socket_addrs()
        .map_err(|e| err(text, format!("cannot resolve host `{host}`: {e}")))?
        .next()
        .ok_or_else(|| err(text, format!("host `{host}` has no address")))
}

impl Endpoint {
    /// Parse `udpout:HOST:PORT`, `udpin:HOST:PORT`, `tcpin:HOST:PORT` or `serial:DEVICE:BAUD`.
    /// `udpout:` without an address is the default 127.0.0.1:14550.
    pub fn parse(text: &str) -> Result<Endpoint, EndpointError> {
        let (kind, rest) = text.split_once(':').ok_or_else(|| {
            err(
                text,
                "expected udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT or serial:DEVICE:BAUD",
            )
        })?;
        match kind {
            "udpout" if rest.is_empty() => Ok(Endpoint::UdpOut(SocketAddr::new(
                IpAddr::V4(Ipv4Addr::LOCALHOST),
                14550,
            ))),
            "udpout" => {
                let a = parse_addr(text, rest)?;
                if a.port() == 0 || a.ip().is_unspecified() {
                    return Err(err(
                        text,
                        "udpout needs a concrete destination address and port",
                    ));
                }
                Ok(Endpoint::UdpOut(a))
            }
            "udpin" => Ok(Endpoint::UdpIn(parse_addr(text, rest)?)),
            "tcpin" => Ok(Endpoint::TcpIn(parse_addr(text, rest)?)),
            "serial" => {
                let (device, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| err(text, "expected serial:DEVICE:BAUD"))?;
                if device.is_empty() {
                    return Err(err(text, "empty serial device"));
                }
                let baud: u32 =
                    baud.parse().ok().filter(|b| *b > 0).ok_or_else(|| {
                        err(text, format!("baud `{baud}` is not a positive number"))
                    })?;
                Ok(Endpoint::Serial {
                    device: device.to_string(),
                    baud,
                })
            }
            other => Err(err(
                text,
                format!("unknown link kind `{other}` (udpout, udpin, tcpin, serial)"),
            )),
        }
    }

    /// Whether everything this link can reach is on this machine (loopback addresses).
    /// Serial links reach a radio, so they are not local.
    pub fn is_local_only(&self) -> bool {
        match self {
            Endpoint::UdpOut(a) | Endpoint::UdpIn(a) | Endpoint::TcpIn(a) => a.ip().is_loopback(),
            Endpoint::Serial { .. } => false,
        }
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Endpoint::UdpOut(a) => write!(f, "udpout:{a}"),
            Endpoint::UdpIn(a) => write!(f, "udpin:{a}"),
            Endpoint::TcpIn(a) => write!(f, "tcpin:{a}"),
            Endpoint::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

impl std::str::FromStr for Endpoint {
    type Err = EndpointError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Endpoint::parse(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind() {
        assert_eq!(
            Endpoint::parse("udpout:127.0.0.1:14550"),
            Ok(Endpoint::UdpOut("127.0.0.1:14550".parse().expect("addr")))
        );
        assert_eq!(
            Endpoint::parse("udpout:"),
            Endpoint::parse(DEFAULT_ENDPOINT)
        );
        assert_eq!(
            Endpoint::parse("udpin:0.0.0.0:14551"),
            Ok(Endpoint::UdpIn("0.0.0.0:14551".parse().expect("addr")))
        );
        assert_eq!(
            Endpoint::parse("tcpin:[::1]:5760"),
            Ok(Endpoint::TcpIn("[::1]:5760".parse().expect("addr")))
        );
        assert_eq!(
            Endpoint::parse("serial:/dev/ttyUSB0:57600"),
            Ok(Endpoint::Serial {
                device: "/dev/ttyUSB0".into(),
                baud: 57600
            })
        );
        assert!(Endpoint::parse("tcpin:localhost:5760").is_ok());
    }

    #[test]
    fn errors_name_the_problem() {
        let e = Endpoint::parse("udp4:1.2.3.4:5").expect_err("unknown kind");
        assert!(e.to_string().contains("unknown link kind `udp4`"), "{e}");
        let e = Endpoint::parse("tcpin:127.0.0.1:99999").expect_err("port");
        assert!(e.to_string().contains("port `99999`"), "{e}");
        let e = Endpoint::parse("serial:/dev/ttyS0:fast").expect_err("baud");
        assert!(e.to_string().contains("baud `fast`"), "{e}");
        assert!(Endpoint::parse("udpout:0.0.0.0:14550").is_err());
        assert!(Endpoint::parse("nothing").is_err());
        for other in ["udp:1.2.3.4:5", "tcpout:1.2.3.4:5", "udpbcast:1.2.3.4:5"] {
            let e = Endpoint::parse(other).expect_err("not a supported kind");
            assert!(e.to_string().contains("unknown link kind"), "{e}");
        }
    }

    #[test]
    fn locality() {
        assert!(
            Endpoint::parse(DEFAULT_ENDPOINT)
                .expect("ok")
                .is_local_only()
        );
        assert!(
            !Endpoint::parse("udpin:0.0.0.0:1")
                .expect("ok")
                .is_local_only()
        );
        assert!(
            !Endpoint::parse("serial:/dev/x:9600")
                .expect("ok")
                .is_local_only()
        );
        for s in [
            "udpout:127.0.0.1:14550",
            "tcpin:[::1]:5760",
            "serial:/dev/x:9600",
        ] {
            assert_eq!(Endpoint::parse(s).expect("ok").to_string(), s);
        }
    }
}

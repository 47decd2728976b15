//! The tokio service: opens the links, runs the [`Core`] in real time against the telemetry
//! feed, hands requests to the gateway and waits for verdicts without holding anything else up.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{broadcast, mpsc, oneshot};
use tokio::task::JoinSet;
use tokio::time::Instant;

use super::endpoint::{Endpoint, EndpointError};
use super::frame::{KeyFileError, SigningKey, raw_bytes};
use super::interface::{GroundCommand, LinkLossAction, TapStats, TelemetryFeed, Verdict};
use super::link::{self, LinkContext, LinkCounters, LinkError};
use super::messages::LinkHealth;
use super::params::ParamTable;
use super::protocol::{Core, CoreConfig, CoreStats, Effect};
use super::tlog::TlogWriter;

/// The MAVLink service's configuration (the gateway fills it from its `[telemetry]` table).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkConfig {
    /// Endpoints (`udpout:HOST:PORT`, `udpin:HOST:PORT`, `tcpin:HOST:PORT`,
    /// `serial:DEVICE:BAUD`); default `udpout:127.0.0.1:14550`.
    pub endpoints: Vec<String>,
    /// Our MAVLink system id.
    pub system_id: u8,
    /// AUTOPILOT_VERSION.uid (none: [`machine_uid`] of the system id).
    pub uid: Option<u64>,
    /// File holding the 32-byte signing key as 64 hex digits. With a key, every outgoing frame
    /// is signed and unsigned or wrongly signed commands, parameter sets, stream requests and
    /// setpoints are refused.
    pub key_file: Option<PathBuf>,
    /// Where to write `telemetry.tlog` (none = no log).
    pub tlog: Option<PathBuf>,
    /// Accept heading/speed setpoints (MANUAL_CONTROL, SET_POSITION_TARGET_LOCAL_NED).
    pub allow_remote_driving: bool,
    /// Full-stick / clamp speed for remote setpoints, m/s.
    pub remote_max_speed_mps: f64,
    /// Full-stick heading rate for MANUAL_CONTROL, rad/s.
    pub remote_max_yaw_rate: f64,
    /// Remote setpoints older than this are released, s.
    pub setpoint_timeout_s: f64,
    /// GCS heartbeat timeout before the link-loss action, s (parameter `GCS_TIMEOUT`).
    pub gcs_timeout_s: f64,
    /// The link-loss action (parameter `GCS_LOSS_ACT`).
    pub link_loss_action: LinkLossAction,
    /// How long to wait for the supervisor's verdict, s (then MAV_RESULT_FAILED).
    pub command_timeout_s: f64,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        let c = CoreConfig::default();
        MavlinkConfig {
            endpoints: vec![super::endpoint::DEFAULT_ENDPOINT.to_string()],
            system_id: c.system_id,
            uid: None,
            key_file: None,
            tlog: None,
            allow_remote_driving: c.allow_remote_driving,
            remote_max_speed_mps: c.remote_max_speed,
            remote_max_yaw_rate: c.remote_max_yaw_rate,
            setpoint_timeout_s: c.setpoint_timeout.as_secs_f64(),
            gcs_timeout_s: c.gcs_timeout.as_secs_f64(),
            link_loss_action: c.link_loss_action,
            command_timeout_s: 1.0,
        }
    }
}

/// Why the service could not start.
#[derive(Debug, thiserror::Error)]
pub enum MavlinkError {
    /// A malformed endpoint.
    #[error(transparent)]
    Endpoint(#[from] EndpointError),
    /// An endpoint that cannot be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The key file.
    #[error(transparent)]
    Key(#[from] KeyFileError),
    /// The tlog file.
    #[error("tlog {}: {source}", path.display())]
    Tlog {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A setting out of range.
    #[error("mavlink.{key}: {reason}")]
    Config {
        /// The key.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// All counters of the service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MavlinkStats {
    /// Protocol counters.
    pub core: CoreStats,
    /// Frames the links lost because they lagged.
    pub tx_dropped: u64,
    /// Send errors.
    pub tx_errors: u64,
    /// Bytes received.
    pub rx_bytes: u64,
    /// TCP clients connected now.
    pub tcp_clients: u64,
    /// TCP clients closed to make room for a new one (a `tcpin` endpoint was full).
    pub tcp_evicted: u64,
    /// TCP clients closed because their socket took no data for [`link::WRITE_STALL`].
    pub tcp_stalled: u64,
    /// Telemetry channel counters.
    pub tap: TapStats,
    /// tlog entries dropped.
    pub tlog_dropped: u64,
    /// Setpoints the gateway did not take (its command queue was full; the next one replaces
    /// it). Link-loss and release notices are never dropped: they wait and are retried.
    pub notices_dropped: u64,
}

/// The warnings for endpoints reachable from other machines (non-loopback address, serial
/// radio) when no signing key is configured.
pub fn exposure_warnings(endpoints: &[Endpoint], signed: bool) -> Vec<String> {
    if signed {
        return Vec::new();
    }
    endpoints
        .iter()
        .filter(|ep| !ep.is_local_only())
        .map(|ep| {
            format!(
                "MAVLink endpoint {ep} is reachable from other machines without signing: \
                 anyone there can arm and command the vehicle; configure mavlink key_file"
            )
        })
        .collect()
}

/// Capacity of the ground-command queue to the gateway.
pub const COMMAND_QUEUE: usize = 32;

/// The channel the service sends [`GroundCommand`]s on; the gateway drains the receiver with
/// `try_recv` (no waiting in the control loop).
pub fn ground_channel() -> (mpsc::Sender<GroundCommand>, mpsc::Receiver<GroundCommand>) {
    mpsc::channel(COMMAND_QUEUE)
}

/// A running service.
pub struct MavlinkService {
    addrs: Vec<(Endpoint, Option<std::net::SocketAddr>)>,
    warnings: Vec<String>,
    stats: Arc<Mutex<MavlinkStats>>,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
}

/// The default AUTOPILOT_VERSION.uid: [`vehicle_uid`](super::messages::vehicle_uid) of the
/// system id and the machine's identity (`/etc/machine-id`, else `/var/lib/dbus/machine-id`,
/// else the host name; none readable: the system id alone). Stable across restarts of one
/// gateway; different for two gateways on two machines or with two system ids.
pub fn machine_uid(system_id: u8) -> u64 {
    let machine = [
        "/etc/machine-id",
        "/var/lib/dbus/machine-id",
        "/proc/sys/kernel/hostname",
    ]
    .iter()
    .find_map(|p| std::fs::read(p).ok().filter(|b| !b.trim_ascii().is_empty()))
    .unwrap_or_default();
    super::messages::vehicle_uid(system_id, machine.trim_ascii())
}

impl MavlinkService {
    /// Parse the configuration, read the key, open every link and start serving. `params` is
    /// the gateway's table (already loaded from its file); `feed` is the service end of
    /// [`telemetry_channel`](super::telemetry_channel); `commands` goes to the gateway.
    pub async fn start(
        cfg: &MavlinkConfig,
        params: ParamTable,
        feed: TelemetryFeed,
        commands: mpsc::Sender<GroundCommand>,
    ) -> Result<MavlinkService, MavlinkError> {
        Self::start_with_tap(cfg, params, feed, commands, None).await
    }

    /// [`MavlinkService::start`], and every packet sent and received (telemetry.tlog's) also
    /// goes to `packets` (run.mcap's `/mavlink/<MSG>`; never blocks the service).
    pub async fn start_with_tap(
        cfg: &MavlinkConfig,
        params: ParamTable,
        feed: TelemetryFeed,
        commands: mpsc::Sender<GroundCommand>,
        packets: Option<super::packet_tap::PacketTap>,
    ) -> Result<MavlinkService, MavlinkError> {
        let positive = |key: &'static str, v: f64| match Duration::try_from_secs_f64(v) {
            Ok(d) if v > 0.0 && v <= 86_400.0 => Ok(d),
            _ => Err(MavlinkError::Config {
                key,
                reason: format!("{v} must be a number of seconds in (0, 86400]"),
            }),
        };
        let core_cfg = CoreConfig {
            system_id: cfg.system_id,
            uid: cfg.uid.unwrap_or_else(|| machine_uid(cfg.system_id)),
            allow_remote_driving: cfg.allow_remote_driving,
            remote_max_speed: cfg.remote_max_speed_mps.max(0.0),
            remote_max_yaw_rate: cfg.remote_max_yaw_rate.max(0.0),
            setpoint_timeout: positive("setpoint_timeout_s", cfg.setpoint_timeout_s)?,
            gcs_timeout: positive("gcs_timeout_s", cfg.gcs_timeout_s)?
                .clamp(Duration::from_millis(500), Duration::from_secs(60)),
            link_loss_action: cfg.link_loss_action,
        };
        let command_timeout = positive("command_timeout_s", cfg.command_timeout_s)?;
        if cfg.system_id == 0 {
            return Err(MavlinkError::Config {
                key: "system_id",
                reason: "0 is the broadcast id; use 1..=255".into(),
            });
        }
        if cfg.uid == Some(0) {
            return Err(MavlinkError::Config {
                key: "uid",
                reason: "0 means \"no uid\" to ground stations; use a non-zero value".into(),
            });
        }
        let endpoints: Vec<Endpoint> = cfg
            .endpoints
            .iter()
            .map(|s| Endpoint::parse(s))
            .collect::<Result<_, _>>()?;
        let key = cfg
            .key_file
            .as_deref()
            .map(SigningKey::from_file)
            .transpose()?;
        let warnings = exposure_warnings(&endpoints, key.is_some());
        for w in &warnings {
            tracing::warn!("{w}");
        }
        let tlog = cfg
            .tlog
            .as_deref()
            .map(|p| {
                TlogWriter::create(p).map_err(|source| MavlinkError::Tlog {
                    path: p.to_path_buf(),
                    source,
                })
            })
            .transpose()?;
        let (out, _) = broadcast::channel::<Arc<[u8]>>(256);
        let (in_tx, in_rx) = mpsc::channel(1024);
        let counters = Arc::new(LinkCounters::default());
        let ctx = LinkContext {
            out: out.clone(),
            inbound: in_tx,
            counters: counters.clone(),
        };
        let mut tasks = JoinSet::new();
        let mut addrs = Vec::new();
        for (i, ep) in endpoints.iter().enumerate() {
            let a = link::open(ep, i, &ctx, &mut tasks).await?;
            tracing::info!(endpoint = %ep, local = ?a, signed = key.is_some(), "MAVLink link open");
            addrs.push((ep.clone(), a));
        }
        drop(ctx);
        let core = Core::new(core_cfg, params, key.as_ref());
        let stats = Arc::new(Mutex::new(MavlinkStats::default()));
        let (stop_tx, stop_rx) = oneshot::channel();
        let runner = Runner {
            core,
            feed,
            commands,
            out,
            counters,
            tlog,
            packets,
            stats: stats.clone(),
            command_timeout,
            notices_dropped: 0,
            pending: Vec::new(),
        };
        let task = tokio::spawn(runner.run(in_rx, stop_rx, tasks));
        Ok(MavlinkService {
            addrs,
            warnings,
            stats,
            stop: Some(stop_tx),
            task: Some(task),
        })
    }

    /// Every endpoint with its bound local address (`udpin`/`tcpin` with port 0 get theirs here;
    /// `udpout` reports its source address; serial has none).
    pub fn local_addrs(&self) -> &[(Endpoint, Option<std::net::SocketAddr>)] {
        &self.addrs
    }

    /// Warnings printed at start (unsigned public endpoints).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Counters now.
    pub fn stats(&self) -> MavlinkStats {
        match self.stats.lock() {
            Ok(g) => *g,
            Err(p) => *p.into_inner(),
        }
    }

    /// Stop serving, close the links, flush the tlog.
    pub async fn shutdown(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.task.take() {
            let _ = t.await;
        }
    }
}

struct Runner {
    core: Core,
    feed: TelemetryFeed,
    commands: mpsc::Sender<GroundCommand>,
    out: broadcast::Sender<Arc<[u8]>>,
    counters: Arc<LinkCounters>,
    tlog: Option<TlogWriter>,
    packets: Option<super::packet_tap::PacketTap>,
    stats: Arc<Mutex<MavlinkStats>>,
    command_timeout: Duration,
    notices_dropped: u64,
    /// Notices that must reach the gateway (the link lost or regained, a setpoint released)
    /// and found its queue full: retried at every pass (at least every `EVENT_POLL`), the
    /// latest link state replacing an older one, never dropped.
    pending: Vec<GroundCommand>,
}

/// The service wakes at least this often to turn supervisor events into STATUSTEXT.
const EVENT_POLL: Duration = Duration::from_millis(10);

impl Runner {
    async fn run(
        mut self,
        mut inbound: mpsc::Receiver<link::Inbound>,
        mut stop: oneshot::Receiver<()>,
        mut links: JoinSet<()>,
    ) {
        let start = Instant::now();
        let (verdict_tx, mut verdicts) = mpsc::channel::<(u64, Verdict)>(64);
        let mut fx: Vec<Effect> = Vec::with_capacity(64);
        loop {
            let now = start.elapsed();
            let wake = self
                .core
                .next_due()
                .map_or(now + EVENT_POLL, |d| d.min(now + EVENT_POLL));
            tokio::select! {
                _ = &mut stop => break,
                _ = tokio::time::sleep_until(start + wake) => {}
                Some(inb) = inbound.recv() => {
                    if let Some(t) = &self.tlog {
                        t.write(&Arc::from(raw_bytes(&inb.frame)));
                    }
                    if let Some(p) = &self.packets {
                        p.record(super::packet_tap::Direction::FromGcs, raw_bytes(&inb.frame));
                    }
                    self.core.on_frame(start.elapsed(), &inb.frame, &mut fx);
                }
                Some((token, v)) = verdicts.recv() => self.core.complete(token, &v, &mut fx),
            }
            while let Some(ev) = self.feed.next_event() {
                self.core.on_event(&ev, &mut fx);
            }
            let (_, snap) = self.feed.latest();
            self.core.set_link_health(self.link_health());
            self.core.tick(start.elapsed(), &snap, &mut fx);
            self.apply(&mut fx, &verdict_tx);
            self.publish_stats();
        }
        links.abort_all();
        self.publish_stats();
        if let Some(t) = self.tlog.take()
            && let Err(e) = t.close()
        {
            tracing::error!(error = %e, "tlog not completely written");
        }
    }

    fn apply(&mut self, fx: &mut Vec<Effect>, verdict_tx: &mpsc::Sender<(u64, Verdict)>) {
        while !self.pending.is_empty() {
            match self.commands.try_send(self.pending.remove(0)) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(cmd)) => {
                    self.pending.insert(0, cmd);
                    break;
                }
                Err(mpsc::error::TrySendError::Closed(_)) => self.pending.clear(),
            }
        }
        // Completing a refused request produces more effects: loop until none are left.
        while !fx.is_empty() {
            let batch: Vec<Effect> = std::mem::take(fx);
            for e in batch {
                match e {
                    Effect::Send(bytes) => {
                        let a: Arc<[u8]> = bytes.into();
                        if let Some(t) = &self.tlog {
                            t.write(&a);
                        }
                        if let Some(p) = &self.packets {
                            p.record(super::packet_tap::Direction::ToGcs, &a);
                        }
                        let _ = self.out.send(a); // no receiver (no link open) is not an error
                    }
                    Effect::Ask { token, request } => {
                        let (tx, rx) = oneshot::channel();
                        match self
                            .commands
                            .try_send(GroundCommand::Request { request, reply: tx })
                        {
                            Ok(()) => {
                                let vt = verdict_tx.clone();
                                let timeout = self.command_timeout;
                                tokio::spawn(async move {
                                    let v = match tokio::time::timeout(timeout, rx).await {
                                        Ok(Ok(v)) => v,
                                        Ok(Err(_)) => {
                                            Verdict::failed("gateway dropped the request")
                                        }
                                        Err(_) => {
                                            Verdict::failed("supervisor did not answer in time")
                                        }
                                    };
                                    let _ = vt.send((token, v)).await;
                                });
                            }
                            Err(mpsc::error::TrySendError::Full(_)) => self.core.complete(
                                token,
                                &Verdict::temporarily_rejected("gateway busy, retry"),
                                fx,
                            ),
                            Err(mpsc::error::TrySendError::Closed(_)) => self.core.complete(
                                token,
                                &Verdict::failed("gateway not running"),
                                fx,
                            ),
                        }
                    }
                    Effect::Tell(cmd) => {
                        let must_arrive = matches!(
                            cmd,
                            GroundCommand::GcsLinkLost { .. }
                                | GroundCommand::GcsLinkRegained
                                | GroundCommand::SetpointReleased
                        );
                        if !self.pending.is_empty() && must_arrive {
                            // Behind earlier ones that wait: in order. A newer link state
                            // replaces a waiting one.
                            let link = |c: &GroundCommand| {
                                matches!(
                                    c,
                                    GroundCommand::GcsLinkLost { .. }
                                        | GroundCommand::GcsLinkRegained
                                )
                            };
                            if link(&cmd) {
                                self.pending.retain(|c| !link(c));
                            }
                            self.pending.push(cmd);
                            continue;
                        }
                        match self.commands.try_send(cmd) {
                            Ok(()) => {}
                            Err(mpsc::error::TrySendError::Full(cmd)) if must_arrive => {
                                self.pending.push(cmd);
                            }
                            Err(_) => {
                                // A setpoint: the next one replaces it.
                                self.notices_dropped += 1;
                                tracing::warn!("gateway command queue full: setpoint dropped");
                            }
                        }
                    }
                }
            }
        }
    }

    fn link_health(&self) -> LinkHealth {
        let c = &self.counters;
        let dropped = c.tx_dropped.load(std::sync::atomic::Ordering::Relaxed)
            + c.tx_errors.load(std::sync::atomic::Ordering::Relaxed);
        let sent = c.tx_frames.load(std::sync::atomic::Ordering::Relaxed);
        let s = self.core.stats();
        LinkHealth {
            drop_rate: (dropped.saturating_mul(10_000) / (sent + dropped).max(1)).min(10_000)
                as u16,
            errors: (s.rx_undecodable + s.rx_bad_signature + s.rx_unsigned_refused)
                .min(u64::from(u16::MAX)) as u16,
        }
    }

    fn publish_stats(&self) {
        use std::sync::atomic::Ordering::Relaxed;
        let c = &self.counters;
        let s = MavlinkStats {
            core: self.core.stats(),
            tx_dropped: c.tx_dropped.load(Relaxed),
            tx_errors: c.tx_errors.load(Relaxed),
            rx_bytes: c.rx_bytes.load(Relaxed),
            tcp_clients: c.tcp_clients.load(Relaxed),
            tcp_evicted: c.tcp_evicted.load(Relaxed),
            tcp_stalled: c.tcp_stalled.load(Relaxed),
            tap: self.feed.stats(),
            tlog_dropped: self.tlog.as_ref().map_or(0, TlogWriter::dropped),
            notices_dropped: self.notices_dropped,
        };
        if let Ok(mut g) = self.stats.lock() {
            *g = s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn bad_settings_are_errors_naming_the_key() {
        for (cfg, key) in [
            (
                MavlinkConfig {
                    gcs_timeout_s: f64::NAN,
                    ..MavlinkConfig::default()
                },
                "gcs_timeout_s",
            ),
            (
                MavlinkConfig {
                    command_timeout_s: 1e300,
                    ..MavlinkConfig::default()
                },
                "command_timeout_s",
            ),
            (
                MavlinkConfig {
                    setpoint_timeout_s: -1.0,
                    ..MavlinkConfig::default()
                },
                "setpoint_timeout_s",
            ),
            (
                MavlinkConfig {
                    system_id: 0,
                    ..MavlinkConfig::default()
                },
                "system_id",
            ),
        ] {
            let (_tap, feed) = super::super::telemetry_channel();
            let (tx, _rx) = ground_channel();
            let e = MavlinkService::start(&cfg, ParamTable::default(), feed, tx)
                .await
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(e.contains(key), "{key}: {e}");
        }
        let (_tap, feed) = super::super::telemetry_channel();
        let (tx, _rx) = ground_channel();
        let cfg = MavlinkConfig {
            endpoints: vec!["tcpin:127.0.0.1:99999".into()],
            ..MavlinkConfig::default()
        };
        let e = MavlinkService::start(&cfg, ParamTable::default(), feed, tx)
            .await
            .err();
        assert!(e.is_some_and(|e| e.to_string().contains("port `99999`")));
    }

    #[test]
    fn public_unsigned_endpoints_warn() {
        let eps: Vec<Endpoint> = [
            "udpout:127.0.0.1:14550",
            "udpin:0.0.0.0:14551",
            "serial:/dev/ttyUSB0:57600",
        ]
        .iter()
        .map(|s| Endpoint::parse(s).expect("valid"))
        .collect();
        let w = exposure_warnings(&eps, false);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].contains("udpin:0.0.0.0:14551") && w[0].contains("without signing"));
        assert!(w[1].contains("serial:/dev/ttyUSB0"));
        assert!(exposure_warnings(&eps, true).is_empty());
        assert!(
            exposure_warnings(&eps[..1], false).is_empty(),
            "the default endpoint is local"
        );
    }
}

//! The MAVLink service of a live run: started on the run's tokio runtime; ground-station
//! commands reach the control loop through the bridge and the [`crate::inbox`], and the control thread's
//! snapshots reach the service through a non-blocking [`Publisher`].

use std::path::PathBuf;

use super::LiveRunError;
use crate::config::GatewayConfig;
use crate::control_thread::ControlEvent;
use crate::mavlink::{self as mav, MavlinkService, bridge};
use crate::telemetry_tap::Publisher;

/// The MAVLink service's configuration, parameter table, and whether sets are persisted.
pub type MavlinkParts = (mav::MavlinkConfig, mav::ParamTable, bool);

/// The MAVLink service for a configuration (none without endpoints and without a tlog).
/// The parameter file, if configured, is loaded first and its values applied to `cfg`.
pub fn parts_for(
    cfg: &mut GatewayConfig,
    tlog: Option<PathBuf>,
) -> Result<Option<MavlinkParts>, crate::mavlink::ParamError> {
    let mut table = crate::telemetry_tap::param_table(cfg)?;
    let persist = crate::telemetry_tap::load_params(cfg, &mut table)?;
    if cfg.telemetry.mavlink.is_empty() && tlog.is_none() {
        return Ok(None);
    }
    Ok(Some((
        crate::telemetry_tap::mavlink_config(cfg, tlog),
        table,
        persist,
    )))
}

/// Starts the service for `parts` (nothing without them), its commands sent on `ext`, its
/// packets also to `packets` (run.mcap's `/mavlink/<MSG>`) when given.
pub fn start(
    rt: &tokio::runtime::Runtime,
    parts: Option<MavlinkParts>,
    ext: crate::inbox::Outbox,
    packets: Option<mav::packet_tap::PacketTap>,
) -> Result<(Option<Publisher>, Option<MavlinkService>), LiveRunError> {
    let Some((mcfg, table, params_persist)) = parts else {
        return Ok((None, None));
    };
    let (tap, feed) = mav::telemetry_channel();
    let (cmd_tx, cmd_rx) = mav::ground_channel();
    let svc = rt
        .block_on(MavlinkService::start_with_tap(
            &mcfg, table, feed, cmd_tx, packets,
        ))
        .map_err(|e| LiveRunError::Mavlink(e.to_string()))?;
    for w in svc.warnings() {
        tracing::warn!("{w}");
    }
    bridge::spawn(
        cmd_rx,
        move |m| match m {
            bridge::ToGateway::Request(r, reply) => {
                ext.request(ControlEvent::Request(r, Some(reply)))
            }
            bridge::ToGateway::Remote(sp) => {
                ext.set_remote(sp);
                true
            }
            bridge::ToGateway::LinkLost { lost, disarm } => {
                ext.set_link_lost(lost, disarm);
                true
            }
        },
        if params_persist {
            bridge::params_at_next_start()
        } else {
            Box::new(|name: &str, _| {
                mav::Verdict::denied(format!(
                    "{name}: no parameter file (telemetry.params_file): not changed"
                ))
            })
        },
    );
    Ok((Some(Publisher::new(tap)), Some(svc)))
}

//! run.mcap: everything a run did on one time axis, for Foxglove and PlotJuggler, written with
//! Foxglove's SDK (the `foxglove` crate): JSON messages with JSON Schemas on the channels
//! `/can/raw` (every frame of can.log), `/can/<MESSAGE>` (the DBC's decoded signals),
//! `/truth` (the simulator's ground truth, one per run.csv row), `/controller` (one per
//! cycle), `/supervisor` (the first state, then transitions and faults), `/mavlink/<MSG>`
//! (telemetry.tlog's packets, through a [`crate::mavlink::packet_tap`]) and `/log` (tracing events as `foxglove.Log`).
//!
//! The time axis is the run's clock: simulated time in lockstep, the monotonic clock live. Each
//! message's MCAP log time is that clock's time in nanoseconds.
//!
//! A [`RunMcap`] formats and writes on the thread that owns it, never the control loop's: in
//! lockstep it is a [`crate::record::WriterThread`]'s sink (backpressure, nothing lost); live,
//! the control thread hands it items through a [`LossyQueue`] (never blocks; a full queue
//! drops the item, counted and reported). The same channels can be served live over the
//! Foxglove WebSocket protocol ([`live::FoxgloveServer`]); a slow client there loses messages
//! (counted), never the recorder's.

mod json;
pub mod live;
mod live_recorder;
pub mod log_tap;
mod mavlink;
mod schemas;

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicU64;
use std::time::Duration;

use foxglove::{Context, McapCompression, McapWriteOptions, McapWriter, McapWriterHandle};
use foxglove::{PartialMetadata, RawChannel, Schema};
use wipcar_dbc::{CanFrame, Database};

use crate::control_cycle::CycleReport;
use crate::record::{Sink, Truth};
use crate::supervisor::SupState;
use json::Obj;
pub use live_recorder::{
    CYCLE_QUEUE, CycleTap, FRAME_QUEUE, LIVE_CLOSE_WAIT, LiveRecorder, LossyQueue, TimedFrame,
};
pub use log_tap::LogRecord;

/// The file name in a run's directory.
pub const FILE_NAME: &str = "run.mcap";

/// Why [`RunMcap::for_run`] failed.
#[derive(Debug, thiserror::Error)]
pub enum RunForError {
    /// run.mcap could not be created.
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: io::Error,
    },
    /// The `--foxglove` server could not start (the line names the address).
    #[error("{0}")]
    Serve(String),
}

/// What the recorder is fed.
// A cycle is carried by value: boxing it would allocate once per cycle on the loop's thread.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub enum McapItem {
    /// A frame on the bus at its time (both directions, as in can.log).
    Frame(Duration, CanFrame),
    /// A control cycle's report, with the simulator's truth at that instant when simulated.
    Cycle(CycleReport, Option<Truth>),
}

/// Messages written per channel kind (what a reader must find).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct McapCounts {
    /// `/can/raw` messages (can.log's lines).
    pub can_raw: u64,
    /// `/can/<MESSAGE>` messages, all messages together.
    pub can_decoded: u64,
    /// `/controller` messages (run.csv's rows).
    pub controller: u64,
    /// `/truth` messages.
    pub truth: u64,
    /// `/supervisor` messages.
    pub supervisor: u64,
    /// `/log` messages.
    pub log: u64,
    /// `/mavlink/<MSG>` messages.
    pub mavlink: u64,
    /// MAVLink packets the tap's queue dropped (live, full).
    pub mavlink_dropped: u64,
    /// Messages the `--foxglove` server dropped for clients that fell behind (all clients).
    pub foxglove_dropped: u64,
}

fn channel(ctx: &Arc<Context>, topic: &str, schema: &serde_json::Value) -> Arc<RawChannel> {
    let title = schema["title"].as_str().unwrap_or(topic).to_string();
    // Infallible: the encoding is given (the builder's only error is a missing encoding).
    match ctx
        .channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(
            title,
            "jsonschema",
            serde_json::to_vec(schema).unwrap_or_default(),
        ))
        .build_raw()
    {
        Ok(c) => c,
        Err(e) => unreachable!("channel {topic}: {e}"),
    }
}

/// The channels of a run, on one Foxglove context: whatever sinks the context has (the MCAP
/// file, a WebSocket server) get every message.
pub struct RunChannels {
    ctx: Arc<Context>,
    db: Database,
    raw: Arc<RawChannel>,
    messages: Vec<Arc<RawChannel>>,
    truth: Arc<RawChannel>,
    controller: Arc<RawChannel>,
    supervisor: Arc<RawChannel>,
    log: Arc<RawChannel>,
    mavlink: mavlink::MavlinkChannels,
    buf: String,
    values: Vec<f64>,
    last_state: Option<SupState>,
    counts: McapCounts,
}

impl RunChannels {
    /// The channels of `db`'s messages and the run's own, on a new context.
    pub fn new(db: &Database) -> Self {
        let ctx = Context::new();
        let messages = db
            .messages()
            .iter()
            .map(|m| {
                channel(
                    &ctx,
                    &format!("/can/{}", m.name()),
                    &schemas::can_message(m),
                )
            })
            .collect();
        RunChannels {
            raw: channel(&ctx, "/can/raw", &schemas::can_raw()),
            messages,
            truth: channel(&ctx, "/truth", &schemas::truth()),
            controller: channel(&ctx, "/controller", &schemas::controller()),
            supervisor: channel(&ctx, "/supervisor", &schemas::supervisor()),
            log: channel(&ctx, "/log", &schemas::foxglove_log()),
            mavlink: mavlink::MavlinkChannels::default(),
            buf: String::with_capacity(1024),
            values: vec![0.0; db.max_signal_count().max(1)],
            last_state: None,
            counts: McapCounts::default(),
            db: db.clone(),
            ctx,
        }
    }

    /// The Foxglove context the channels live on (add sinks to it).
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// What was written so far.
    pub fn counts(&self) -> McapCounts {
        self.counts
    }

    fn emit(ch: &RawChannel, buf: &str, t: Duration) {
        ch.log_with_meta(
            buf.as_bytes(),
            PartialMetadata {
                log_time: Some(t.as_nanos() as u64),
            },
        );
    }

    /// One item.
    pub fn put(&mut self, item: &McapItem) {
        match item {
            McapItem::Frame(t, f) => self.frame(*t, f),
            McapItem::Cycle(r, truth) => self.cycle(r, truth.as_ref()),
        }
    }

    /// A frame: `/can/raw`, and its message's channel when the DBC knows it.
    pub fn frame(&mut self, t: Duration, f: &CanFrame) {
        let idx = self.db.index_of_id(f.id());
        let codec = idx.map(|i| &self.db.messages()[i]);
        Obj::start(&mut self.buf)
            .int("id", i64::from(f.id().raw()))
            .bool("extended", f.id().is_extended())
            .bool("fd", f.is_fd())
            .bool("brs", f.fd_flags().is_some_and(|x| x.brs))
            .int("dlc", f.len() as i64)
            .hex("data", f.data())
            .opt_str("message", codec.map(|m| m.name()))
            .end();
        Self::emit(&self.raw, &self.buf, t);
        self.counts.can_raw += 1;
        // A frame of the wrong length is in /can/raw only (the codec refuses it).
        if let (Some(i), Some(m)) = (idx, codec)
            && f.len() == m.len()
            && m.decode(f, &mut self.values).is_ok()
        {
            let mut o = Obj::start(&mut self.buf);
            for (k, s) in m.signals().iter().enumerate() {
                if m.signal_is_active(k, &self.values) {
                    o.num(s.name(), self.values[k]);
                }
            }
            o.end();
            Self::emit(&self.messages[i], &self.buf, t);
            self.counts.can_decoded += 1;
        }
    }

    /// A cycle: `/controller`, `/truth` (when simulated), `/supervisor` (first cycle,
    /// transitions, faults).
    pub fn cycle(&mut self, r: &CycleReport, truth: Option<&Truth>) {
        let t = r.now;
        let row = &r.row;
        let i = &r.internals;
        Obj::start(&mut self.buf)
            .str("state", row.state)
            .num("ref_time", r.ref_t)
            .num("ref_heading", row.ref_heading)
            .num("ref_tilt", row.ref_tilt)
            .num("ref_speed", row.ref_speed)
            .num("meas_heading", row.meas_heading)
            .num("meas_tilt", row.meas_tilt)
            .num("meas_heading_rate", row.meas_heading_rate)
            .num("meas_tilt_rate", row.meas_tilt_rate)
            .num("meas_speed", row.meas_speed)
            .num("error_heading", row.ref_heading - row.meas_heading)
            .num("error_tilt", row.ref_tilt - row.meas_tilt)
            .num("error_speed", row.ref_speed - row.meas_speed)
            .num("filtered_error_heading", i.filtered_error_heading)
            .num("filtered_error_tilt", i.filtered_error_tilt)
            .num("network_output_heading", i.network_output_heading)
            .num("network_output_tilt", i.network_output_tilt)
            .num("weight_norm_heading", i.weight_norm_heading)
            .num("weight_norm_tilt", i.weight_norm_tilt)
            .num("robust_heading", i.robust_heading)
            .num("robust_tilt", i.robust_tilt)
            .num("tau_heading", i.tau_heading)
            .num("tau_forward", i.tau_forward)
            .num("torque_commanded_left", r.controller_torque[0])
            .num("torque_commanded_right", r.controller_torque[1])
            .num("torque_limited_left", row.cmd_torque[0])
            .num("torque_limited_right", row.cmd_torque[1])
            .bool("saturated", i.saturated)
            .bool("triggered", r.triggered)
            .bool("overran", r.overran)
            .num("latency_us", row.cycle_latency_us)
            .end();
        Self::emit(&self.controller, &self.buf, t);
        self.counts.controller += 1;
        if let Some(tr) = truth {
            let ([h, d, a], [w, v, ad]) = (tr.zeta, tr.zeta_dot);
            Obj::start(&mut self.buf)
                .num("heading", h)
                .num("distance", d)
                .num("tilt", a)
                .num("heading_rate", w)
                .num("speed", v)
                .num("tilt_rate", ad)
                .num("applied_torque_left", tr.applied_torque[0])
                .num("applied_torque_right", tr.applied_torque[1])
                .num("disturbance_heading", tr.disturbance[0])
                .num("disturbance_forward", tr.disturbance[1])
                .num("disturbance_tilt", tr.disturbance[2])
                .end();
            Self::emit(&self.truth, &self.buf, t);
            self.counts.truth += 1;
        }
        let d = &r.decision;
        // A request (the arm switch, a ground station) changes the state before the cycle's
        // update, which then reports no transition: the change is seen against the last state.
        let transition = d.transition.or(match self.last_state {
            Some(last) if last != d.state => Some((last, d.state)),
            _ => None,
        });
        if self.last_state.is_none() || transition.is_some() || d.new_fault.is_some() {
            self.last_state = Some(d.state);
            Obj::start(&mut self.buf)
                .str("state", d.state.name())
                .str("fault_code", d.fault_code.name())
                .bool("motors_enabled", d.motors_enabled)
                .bool("speed_to_zero", d.speed_to_zero)
                .opt_str("transition_from", transition.map(|(f, _)| f.name()))
                .opt_str("transition_to", transition.map(|(_, to)| to.name()))
                .opt_str("fault_cause", d.new_fault.map(|f| f.cause.name()))
                .opt_str("fault_action", d.new_fault.map(|f| f.action.name()))
                .opt_str("fault_from", d.new_fault.map(|f| f.from.name()))
                .end();
            Self::emit(&self.supervisor, &self.buf, t);
            self.counts.supervisor += 1;
        }
    }

    /// A MAVLink packet on its `/mavlink/<MSG>` channel.
    pub fn mavlink(&mut self, p: &crate::mavlink::packet_tap::Packet) {
        if let Some(ch) = self.mavlink.format(&self.ctx, p, &mut self.buf) {
            Self::emit(&ch, &self.buf, Duration::from_nanos(p.t_ns));
            self.counts.mavlink += 1;
        }
    }

    /// A tracing event as `foxglove.Log`.
    pub fn log(&mut self, rec: &LogRecord) {
        let t = Duration::from_nanos(rec.t_ns);
        Obj::start(&mut self.buf)
            .time("timestamp", rec.t_ns)
            .int("level", i64::from(rec.level))
            .str("message", &rec.message)
            .str("name", &rec.target)
            .str("file", rec.file.as_deref().unwrap_or(""))
            .int("line", i64::from(rec.line.unwrap_or(0)))
            .end();
        Self::emit(&self.log, &self.buf, t);
        self.counts.log += 1;
    }
}

/// The file under run.mcap's writer: records the first write error, and refuses every write
/// after it at once (the writer would otherwise try, and report, each of the messages left).
struct WatchedFile {
    file: File,
    failed: Arc<std::sync::OnceLock<String>>,
}

impl WatchedFile {
    fn check<T>(&self, r: io::Result<T>) -> io::Result<T> {
        // An interrupted call is retried by the writer above, not a failure of the file.
        if let Err(e) = &r
            && e.kind() != io::ErrorKind::Interrupted
        {
            let _ = self.failed.set(e.to_string());
        }
        r
    }
    fn refuse(&self) -> io::Result<()> {
        match self.failed.get() {
            Some(e) => Err(io::Error::other(e.clone())),
            None => Ok(()),
        }
    }
}

impl io::Write for WatchedFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.refuse()?;
        let r = self.file.write(buf);
        self.check(r)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.refuse()?;
        let r = self.file.flush();
        self.check(r)
    }
}

impl io::Seek for WatchedFile {
    fn seek(&mut self, pos: io::SeekFrom) -> io::Result<u64> {
        self.refuse()?;
        let r = self.file.seek(pos);
        self.check(r)
    }
}

/// run.mcap being written: the run's channels with an MCAP file as their sink, and the
/// tracing events of the run ([`log_tap`]) merged in as they come.
///
/// A write error ends the file, not the run: the first one is reported once (a warning naming
/// the file and the error), the channels go on to a live server if there is one, and
/// [`RunMcap::finish`] returns that error.
pub struct RunMcap {
    channels: RunChannels,
    file: Option<McapWriterHandle<BufWriter<WatchedFile>>>,
    /// The file's first write error (set by its [`WatchedFile`]).
    failed: Arc<std::sync::OnceLock<String>>,
    path: PathBuf,
    logs: Option<log_tap::LogSubscription>,
    server: Option<live::FoxgloveServer>,
    packets: Option<crate::mavlink::packet_tap::PacketFeed>,
    since_drain: u32,
}

impl RunMcap {
    /// Creates (truncates) `path` with the channels of `db`; tracing events from now on go to
    /// `/log` (see [`log_tap`]).
    pub fn create(path: &Path, db: &Database) -> io::Result<Self> {
        let mut m = Self::create_offline(path, db)?;
        m.logs = Some(log_tap::subscribe());
        Ok(m)
    }

    /// [`RunMcap::create`] without the tracing events (`/log` stays empty, the log tap is not
    /// taken): an offline run (a study's) has no clock to stamp them, and may run beside
    /// others whose events are not its own.
    pub fn create_offline(path: &Path, db: &Database) -> io::Result<Self> {
        let channels = RunChannels::new(db);
        let failed = Arc::<std::sync::OnceLock<String>>::default();
        let w = BufWriter::with_capacity(
            1 << 20,
            WatchedFile {
                file: File::create(path)?,
                failed: failed.clone(),
            },
        );
        let opts = McapWriteOptions::new()
            .compression(Some(McapCompression::Lz4))
            .compression_level(LZ4_FAST_LEVEL)
            .chunk_size(Some(4 << 20));
        let file = McapWriter::with_options(opts)
            .context(channels.context())
            .create(w)
            .map_err(|e| io::Error::other(format!("{}: {e}", path.display())))?;
        Ok(RunMcap {
            channels,
            file: Some(file),
            failed,
            path: path.to_path_buf(),
            logs: None,
            server: None,
            packets: None,
            since_drain: 0,
        })
    }

    /// The run's channels without a file (`--foxglove` with `--no-mcap`).
    pub fn without_file(db: &Database) -> Self {
        RunMcap {
            channels: RunChannels::new(db),
            file: None,
            failed: Arc::default(),
            path: PathBuf::from("(no file)"),
            logs: Some(log_tap::subscribe()),
            server: None,
            packets: None,
            since_drain: 0,
        }
    }

    /// What a run asks for: run.mcap at `file` (when given) and the channels served at
    /// `foxglove` (when given; its `ws://` address printed on a line of its own, the port the
    /// OS chose for port 0); `None` when neither. Errors are one line: the file's name and the
    /// reason ([`RunForError::File`]), or the address's ([`RunForError::Serve`]).
    pub fn for_run(
        file: Option<&Path>,
        foxglove: Option<&str>,
        db: &Database,
    ) -> Result<Option<Self>, RunForError> {
        let mut m = match (file, foxglove) {
            (Some(path), _) => Self::create(path, db).map_err(|e| RunForError::File {
                path: path.to_path_buf(),
                source: e,
            })?,
            (None, Some(_)) => Self::without_file(db),
            (None, None) => return Ok(None),
        };
        if let Some(addr) = foxglove {
            let url = m.serve(addr).map_err(RunForError::Serve)?;
            println!("wipcar-gateway: foxglove server {url}");
        }
        Ok(Some(m))
    }

    /// Serves the channels live at `addr` (`--foxglove HOST:PORT`) until the recorder closes;
    /// returns the server's `ws://` address. The error is one line naming the address.
    pub fn serve(&mut self, addr: &str) -> Result<String, String> {
        let server = live::FoxgloveServer::start(self.channels.context(), addr)?;
        let url = server.url();
        self.server = Some(server);
        Ok(url)
    }

    /// The channels (to add a WebSocket server to their context, or MAVLink at the end).
    pub fn channels(&mut self) -> &mut RunChannels {
        &mut self.channels
    }

    /// The run's clock as `/log` should stamp events that carry no time of their own.
    pub fn set_log_clock(&self, now: Arc<AtomicU64>) {
        if let Some(l) = &self.logs {
            l.set_clock(now);
        }
    }

    /// `/mavlink/<MSG>` from now on: the packets `feed` brings (drained with the log events).
    pub fn set_mavlink(&mut self, feed: crate::mavlink::packet_tap::PacketFeed) {
        self.packets = Some(feed);
    }

    /// After the file's first write error: detaches the file (reported once); true when
    /// nothing is left to write to (no live server either).
    fn file_failed(&mut self) -> bool {
        let Some(e) = self.failed.get() else {
            return false;
        };
        if let Some(f) = self.file.take() {
            // Its close fails on the same error, already recorded.
            let _ = f.close();
            tracing::warn!(file = %self.path.display(), error = %e, "run.mcap: write failed; the rest of the run is not in it");
        }
        self.server.is_none()
    }

    /// One item (and the log events queued since the last look, every so often).
    pub fn put(&mut self, item: &McapItem) {
        if self.file_failed() {
            return;
        }
        self.channels.put(item);
        self.since_drain += 1;
        if self.since_drain >= LOG_DRAIN_EVERY {
            self.drain_logs();
        }
    }

    /// Writes the log events and MAVLink packets queued so far.
    /// (At most a queue's worth of each, so a writer that raises events as it writes them
    /// cannot keep the loop going.)
    pub fn drain_logs(&mut self) {
        self.since_drain = 0;
        let written = !self.file_failed();
        if let Some(l) = &self.logs {
            for _ in 0..log_tap::QUEUE {
                let Some(rec) = l.try_recv() else { break };
                if written {
                    self.channels.log(&rec);
                }
            }
        }
        if let Some(f) = &self.packets {
            // Packets raise no packets: all of them (a lockstep tap's queue has no bound).
            while let Some(p) = f.try_recv() {
                if written {
                    self.channels.mavlink(&p);
                }
            }
        }
    }

    /// Flushes and closes the file; the counts of messages written.
    pub fn finish(mut self) -> io::Result<McapCounts> {
        self.close()
    }

    fn close(&mut self) -> io::Result<McapCounts> {
        self.drain_logs();
        if let Some(l) = self.logs.take() {
            // What arrived while the last drain ran is not written: counted with the drops.
            let mut dropped = l.dropped();
            for _ in 0..log_tap::QUEUE {
                if l.try_recv().is_none() {
                    break;
                }
                dropped += 1;
            }
            drop(l);
            if dropped > 0 {
                tracing::warn!(dropped, file = %self.path.display(), "log events not recorded in /log (queue full)");
            }
        }
        if let Some(f) = self.packets.take() {
            self.channels.counts.mavlink_dropped = f.dropped();
            if f.dropped() > 0 {
                tracing::warn!(dropped = f.dropped(), file = %self.path.display(), "MAVLink packets not recorded in /mavlink (queue full)");
            }
        }
        if let Some(s) = self.server.take() {
            let url = s.url();
            let dropped = s.stop();
            self.channels.counts.foxglove_dropped = dropped;
            // On stdout, after the line that gave the address: what the clients missed.
            println!(
                "wipcar-gateway: foxglove closed: {dropped} messages dropped for clients that fell behind ({url})"
            );
            if dropped > 0 {
                tracing::warn!(dropped, server = %url, "foxglove: clients fell behind; messages dropped from their outboxes");
            }
        }
        self.file_failed();
        if let Some(e) = self.failed.get() {
            // The caller names the file.
            return Err(io::Error::other(format!("write failed: {e}")));
        }
        if let Some(f) = self.file.take() {
            f.close()
                .map_err(|e| io::Error::other(format!("{}: {e}", self.path.display())))?;
        }
        Ok(self.channels.counts())
    }
}

/// The writer thread of a run in lockstep (a full queue waits: the world waits for its file)
/// over `mcap`, and `log_clock`, the clock that stamps `/log` events without a time of their own
/// (publish each cycle's time to it with [`log_tap::publish_time`]).
pub fn lockstep_writer(
    mcap: RunMcap,
    log_clock: Arc<AtomicU64>,
) -> io::Result<(crate::record::WriterThread<McapItem>, Arc<AtomicU64>)> {
    mcap.set_log_clock(log_clock.clone());
    let w = crate::record::WriterThread::spawn("gw-run-mcap", McapSink::new(mcap))?;
    Ok((w, log_clock))
}

/// LZ4's level for run.mcap's chunks: -1, liblz4's "fast acceleration" of 2 (LZ4F reads the
/// level as a C `int`, negative values trading a little ratio for speed; the lz4 crate's binding
/// declares the field `u32`, so -1 goes as its two's-complement bits, `u32::MAX`). On the 30 s
/// `demo --fast` it takes about a fifth off the whole command's wall for a file 2 % larger
/// (docs/gateway.md, run.mcap).
const LZ4_FAST_LEVEL: u32 = u32::MAX;

/// Log events are picked up every this many items (and at the end).
const LOG_DRAIN_EVERY: u32 = 256;

/// A [`RunMcap`] as a [`crate::record::WriterThread`]'s sink.
pub struct McapSink {
    mcap: RunMcap,
    /// Where the counts go at the end (read after the thread is joined).
    pub counts: Arc<std::sync::Mutex<McapCounts>>,
}

impl McapSink {
    /// A sink over `mcap`.
    pub fn new(mcap: RunMcap) -> Self {
        McapSink {
            mcap,
            counts: Arc::default(),
        }
    }
}

impl Sink<McapItem> for McapSink {
    fn put(&mut self, item: &McapItem) -> io::Result<()> {
        self.mcap.put(item);
        Ok(())
    }
    fn close(mut self) -> io::Result<()> {
        let c = self.mcap.close()?;
        if let Ok(mut g) = self.counts.lock() {
            *g = c;
        }
        Ok(())
    }
}

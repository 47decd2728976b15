//! The control-loop core: synchronous, steppable, allocation-free per cycle.
//!
//! A driver feeds it every received frame ([`ControlCore::on_frame`]); an accepted `IMU_TILT`
//! frame (the last frame of the IMU's 2 ms slot, so the heading, wheel and pedal values of that
//! instant are already in) asks for a cycle now. If no such frame arrives by
//! [`ControlCore::deadline`] (the nominal next cycle plus `deadline_slack` of a period), the
//! driver runs the cycle at the deadline anyway, and then every period on absolute deadlines
//! while the IMU stays silent: the cycle sees the IMU's age pass its timeout and the supervisor
//! zeroes the torque within one period of the timeout. Why this choice (and not a free-running
//! timer) is in `docs/gateway.md`.
//!
//! One cycle ([`ControlCore::cycle`]): read the latest valid values of every node, let the
//! supervisor decide, step the pedals' speed reference and the outer speed loop, run the
//! controller (Armed only), apply the torque limits, send both wheel commands (E2E), then
//! GW_STATE at its own cycle time (and at once on a state change); record latency, jitter and
//! overruns. The same core runs in real time (a control thread, see [`crate::control_thread`])
//! and on simulated time in lockstep with the simulated vehicle (the lab's lockstep run).

use std::time::Duration;

use wipcar_controller::{Controller, Internals, Measurement, Reference, SpeedLoop};
use wipcar_dbc::{CanFrame, Database};
use wipcar_drivers::{BusState, Clock, MonotonicClock};

use crate::config::GatewayConfig;

mod references;

use crate::inputs::{FrameKind, InputCounters, InputSnapshot, Inputs, MappingError, check_mapping};
use crate::limits::{TorqueLimiter, TorqueLimits};
use crate::outputs::{EncodeFailed, Outputs};
use crate::record::CycleRow;
use crate::speed_ref::{SpeedRef, SpeedRefLimits};
use crate::stats::CycleTiming;
use crate::supervisor::{
    Decision, FaultCode, FaultRecord, Refusal, Request, SupState, Supervisor, SupervisorConfig,
};
use references::CycleRefs;
pub use references::{HeadingRef, RemoteDrive, RemoteHeading, SpeedSource};

/// Everything the core needs besides the DBC and the controller.
#[derive(Debug, Clone)]
pub struct CoreOptions {
    /// Speed reference source.
    pub speed_source: SpeedSource,
    /// Heading reference.
    pub heading_ref: HeadingRef,
    /// Wheel radius, m (wheel speeds -> forward speed).
    pub wheel_radius: f64,
    /// The outer speed loop.
    pub speed_loop: wipcar_controller::SpeedLoopConfig,
    /// The references' time starts at the first arming (a real-time run against a vehicle
    /// held on its stand until enabled) instead of at the clock's zero.
    pub ref_time_from_arming: bool,
}

/// Why the core could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// DBC and mapping disagree.
    #[error(transparent)]
    Mapping(#[from] MappingError),
    /// The speed loop's configuration is invalid.
    #[error("controller.speed_loop: {0}")]
    SpeedLoop(String),
}

/// What one cycle did (for logs, telemetry and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleReport {
    /// The row for run.csv (without ground truth).
    pub row: CycleRow,
    /// The supervisor's decision.
    pub decision: Decision,
    /// What was read.
    pub inputs: InputSnapshot,
    /// The controller's internals (zeros when not armed).
    pub internals: Internals,
    /// The controller's wheel torques [left, right] before the torque limiter, N m (zero when
    /// not armed); `row.cmd_torque` is what the limiter let through.
    pub controller_torque: [f64; 2],
    /// Whether an IMU frame triggered it (else the fallback deadline).
    pub triggered: bool,
    /// The cycle overran its period.
    pub overran: bool,
    /// Frames this cycle could not send (transmit queue full, bus error).
    pub tx_failed: u32,
    /// The references' time, s (the clock's, or since the first arming).
    pub ref_t: f64,
    /// The clock's time of the cycle (the row's `t`, exactly).
    pub now: Duration,
}

/// A callback run after every cycle (telemetry, logs); it must not block.
pub type CycleHook<'a> = dyn FnMut(&mut ControlCore, &CycleReport) + 'a;

/// A [`CycleHook`] that can move to the control thread.
pub type SendCycleHook = dyn FnMut(&mut ControlCore, &CycleReport) + Send;

/// Capacity of the fault log (kept without allocation while it lasts; later faults are
/// counted, the log keeps the first ones).
pub const FAULT_LOG_CAPACITY: usize = 256;

/// The control-loop core.
pub struct ControlCore {
    inputs: Inputs,
    outputs: Outputs,
    sup: Supervisor,
    ctrl: Box<dyn Controller + Send>,
    speed_loop: SpeedLoop,
    speed_ref: SpeedRef,
    limiter: TorqueLimiter,
    timing: CycleTiming,
    perf: MonotonicClock,
    period: Duration,
    slack: Duration,
    opts: CoreOptions,
    auto_arm: bool,
    next_deadline: Option<Duration>,
    last_state_tx: Option<Duration>,
    last_state: SupState,
    arm_switch_last: bool,
    remote: Option<RemoteDrive>,
    remote_heading: f64,
    allow_remote: bool,
    link_lost: bool,
    faults: Vec<FaultRecord>,
    faults_dropped: u64,
    frames_tx: u64,
    tx_errors: u64,
    bus_state: BusState,
    consecutive_overruns: u32,
    overrun_fault_count: u32,
    last_health: crate::supervisor::Health,
    last: Option<CycleReport>,
    ref_t0: Option<Duration>,
    /// The origin of a heading reference taken at arming ([`HeadingRef::from_arming`]).
    heading_origin: references::HeadingOrigin,
    /// `[controller] preset` (for summary.json).
    preset: crate::controllers::Preset,
}

impl ControlCore {
    /// Builds the core from the configuration, the loaded DBC, a controller and the options.
    pub fn new(
        cfg: &GatewayConfig,
        db: &Database,
        ctrl: Box<dyn Controller + Send>,
        opts: CoreOptions,
    ) -> Result<Self, CoreError> {
        // The mapping against the DBC first (errors name the configuration key); then each
        // direction resolves its own messages and signals.
        check_mapping(db, &cfg.dbc.mapping)?;
        let inputs = Inputs::new(db, &cfg.dbc.mapping, cfg.timeouts, opts.wheel_radius)?;
        let outputs = Outputs::new(db, &cfg.dbc.mapping)?;
        let period = cfg.period();
        let l = &cfg.limits;
        Ok(ControlCore {
            inputs,
            outputs,
            sup: Supervisor::new(SupervisorConfig {
                fall_tilt_rad: l.fall_tilt_rad,
                tilt_window_rad: cfg.arming.tilt_window_rad,
                recovery_hold: Duration::from_secs_f64(cfg.arming.recovery_hold_s),
                motor_enable_grace: Duration::from_secs_f64(cfg.arming.motor_enable_grace_ms / 1e3),
                require_seat_occupied: cfg.arming.require_seat_occupied,
            }),
            ctrl,
            speed_loop: SpeedLoop::new(opts.speed_loop)
                .map_err(|e| CoreError::SpeedLoop(e.to_string()))?,
            speed_ref: SpeedRef::new(SpeedRefLimits {
                max_forward: l.speed_mps,
                max_reverse: l.reverse_speed_mps,
                accel: l.accel_mps2,
                decel: l.decel_mps2,
            }),
            limiter: TorqueLimiter::new(TorqueLimits {
                max: l.torque_nm,
                slew: l.torque_slew_nm_per_s,
            }),
            timing: CycleTiming::new(period),
            perf: MonotonicClock::new(),
            period,
            slack: period.mul_f64(cfg.control.deadline_slack),
            opts,
            auto_arm: cfg.arming.auto_arm,
            next_deadline: None,
            last_state_tx: None,
            last_state: SupState::Init,
            arm_switch_last: false,
            remote: None,
            remote_heading: 0.0,
            allow_remote: cfg.telemetry.allow_remote_driving,
            link_lost: false,
            faults: Vec::with_capacity(FAULT_LOG_CAPACITY),
            faults_dropped: 0,
            frames_tx: 0,
            tx_errors: 0,
            bus_state: BusState::ErrorActive,
            consecutive_overruns: 0,
            overrun_fault_count: cfg.control.overrun_fault_count,
            last_health: crate::supervisor::Health::default(),
            last: None,
            ref_t0: None,
            heading_origin: references::HeadingOrigin::new(),
            preset: cfg.controller.preset,
        })
    }

    /// The ids the core receives (for acceptance filters).
    pub fn rx_ids(&self) -> [wipcar_dbc::CanId; 5] {
        self.inputs.ids()
    }

    /// The nominal period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Feeds one received frame; returns true when it asks for a cycle now.
    pub fn on_frame(&mut self, frame: &CanFrame, at: Duration) -> bool {
        let href = self.opts.heading_ref.at(0.0).0;
        self.inputs.on_frame(frame, at, href) == FrameKind::Trigger
    }

    /// When the timer must run a cycle if no trigger frame came (None before the first cycle:
    /// the driver starts with `start`): the periodic fallback deadline, or earlier, the instant
    /// a node that was fresh at the last cycle times out (so the supervisor sees the timeout
    /// when it happens, not up to a period later).
    pub fn deadline(&self) -> Option<Duration> {
        match (self.next_deadline, self.inputs.next_expiry()) {
            (Some(d), Some(e)) => Some(d.min(e)),
            (d, _) => d,
        }
    }

    /// Starts the deadline chain at `t` (the first fallback cycle is due one period plus the
    /// slack later).
    pub fn start(&mut self, t: Duration) {
        self.next_deadline = Some(t + self.period + self.slack);
    }

    /// The CAN controller's state at `now`, read by the driver before every cycle: bus-off is
    /// a fault in that cycle; error-passive (the controller still takes part, an error
    /// counter is at 128 or more) is logged and reported (health, telemetry), not a fault.
    pub fn set_bus_state(&mut self, state: BusState, now: Duration) {
        if state != self.bus_state {
            let t = now.as_secs_f64();
            match state {
                BusState::BusOff => {
                    tracing::error!(t, "CAN bus is bus-off: torque off (fault BUS_OFF)")
                }
                BusState::ErrorPassive => {
                    tracing::warn!(
                        t,
                        "CAN controller is error-passive (error counter at 128 or more)"
                    )
                }
                BusState::ErrorActive => {
                    tracing::info!(t, from = ?self.bus_state, "CAN controller back to error-active")
                }
            }
            self.bus_state = state;
        }
    }

    /// The CAN controller's state as last set.
    pub fn bus_state(&self) -> BusState {
        self.bus_state
    }

    /// The encoders of the frames the core sends (the torque-off gate clones them).
    pub fn outputs(&self) -> &Outputs {
        &self.outputs
    }

    /// The gateway's own failure outside a cycle (a panic, a stalled loop): Fault INTERNAL
    /// recorded, as a non-finite torque is in a cycle.
    pub fn internal_fault(&mut self, now: Duration) {
        if let Some(r) = self.sup.internal_fault(now) {
            self.log_fault(r);
        }
    }

    /// The end of a live run: the supervisor to EStop, the limiter off, without frames (the
    /// driver's torque-off gate sends them).
    pub fn shutdown(&mut self, now: Duration) {
        self.sup.shutdown(now);
        self.limiter.off();
    }

    /// Sets or clears a remote-driving setpoint (ignored unless remote driving is allowed).
    pub fn set_remote(&mut self, sp: Option<RemoteDrive>) {
        if !self.allow_remote {
            return;
        }
        if let Some(RemoteDrive {
            heading: RemoteHeading::Rate(_),
            ..
        }) = sp
            && self.remote.is_none()
        {
            self.remote_heading = self.last.map_or(0.0, |r| r.row.meas_heading);
        }
        self.remote = sp;
    }

    /// Ground link lost (speed reference to zero while balancing) or back.
    pub fn set_link_lost(&mut self, lost: bool) {
        self.link_lost = lost;
    }

    /// A supervisor request (arm switch, ground station, signal), judged on the last cycle's
    /// health. An accepted e-stop is recorded as a fault.
    pub fn request(&mut self, now: Duration, req: Request) -> Result<SupState, Refusal> {
        let (res, rec) = self.sup.request(now, req, &self.last_health);
        if let Some(r) = rec {
            self.log_fault(r);
        }
        res
    }

    /// Why arming would be refused now, if it would.
    pub fn arm_check(&self) -> Result<(), Refusal> {
        self.sup.arm_check(&self.last_health)
    }

    fn log_fault(&mut self, r: FaultRecord) {
        if self.faults.len() < self.faults.capacity() {
            self.faults.push(r);
        } else {
            self.faults_dropped += 1;
        }
    }

    /// Runs one cycle at `now`; `trigger_at` is the arrival time of the IMU frame that asked
    /// for it (None: the fallback deadline). Frames go to `sink`, which returns false when a
    /// frame could not be queued.
    pub fn cycle(
        &mut self,
        now: Duration,
        trigger_at: Option<Duration>,
        sink: &mut dyn FnMut(CanFrame) -> bool,
    ) -> CycleReport {
        let perf_start = self.perf.now();
        let t = now.as_secs_f64();
        let dt = self.period.as_secs_f64();
        let (snap, mut decision) = self.read_and_decide(now);
        let armed = decision.motors_enabled;
        let refs = self.references(now, &decision, &snap, dt);
        let (mut cmd, internals, controller_torque) =
            self.control(armed, &snap, &refs.reference, dt);
        // The controller failed: its law's forces are not numbers (weights gone NaN, an
        // overflow). The controller's own clamp and the limiter would make that a silent zero
        // torque, and the car would fall with nobody told: it is the gateway's own fault,
        // INTERNAL, torque off in this very cycle.
        let law_failed = !(internals.tau_heading.is_finite()
            && internals.tau_forward.is_finite()
            && cmd.iter().all(|t| t.is_finite()));
        if armed && law_failed {
            if let Some(r) = self.sup.internal_fault(now) {
                self.log_fault(r);
                decision.new_fault = Some(r);
                let from = decision.transition.map_or(SupState::Armed, |(f, _)| f);
                decision.transition = Some((from, self.sup.state()));
            }
            decision.state = self.sup.state();
            decision.fault_code = self.sup.fault_code();
            decision.motors_enabled = false;
            decision.speed_to_zero = false;
            cmd = self.limiter.off();
        }
        let (tx_failed, perf_end) = self.write(now, &decision, cmd, &refs, sink);

        // Timing: queueing delay on the bus clock + compute time on the performance clock.
        let queued = trigger_at.map_or(Duration::ZERO, |a| now.saturating_sub(a));
        let compute = perf_end.saturating_sub(perf_start);
        let latency = queued + compute;
        let overran = self.timing.record(now, queued, compute);
        self.timing.record_trigger(trigger_at);
        // Log lines only now, after the cycle's frames are out.
        decision.log(now);
        if overran {
            self.consecutive_overruns = self.consecutive_overruns.saturating_add(1);
        } else {
            self.consecutive_overruns = 0;
        }
        self.schedule_next(now, trigger_at);

        let row = CycleRow {
            t,
            state: decision.state.name(),
            ref_heading: refs.reference.heading,
            ref_tilt: refs.reference.tilt,
            ref_speed: refs.v_ref,
            meas_heading: snap.meas.heading,
            meas_tilt: snap.meas.tilt,
            meas_heading_rate: snap.meas.heading_rate,
            meas_tilt_rate: snap.meas.tilt_rate,
            meas_speed: snap.meas.speed,
            truth: None,
            cmd_torque: cmd,
            weight_norm_heading: internals.weight_norm_heading,
            weight_norm_tilt: internals.weight_norm_tilt,
            cycle_latency_us: latency.as_secs_f64() * 1e6,
        };
        let report = CycleReport {
            row,
            decision,
            inputs: snap,
            internals,
            controller_torque,
            triggered: trigger_at.is_some(),
            overran,
            tx_failed,
            ref_t: refs.ref_t,
            now,
        };
        self.last = Some(report);
        report
    }

    /// Read: every node's latest values; decide: the arm switch, the demo's auto-arm and the
    /// supervisor's update (a new arming resets the controller and the speed loops).
    fn read_and_decide(&mut self, now: Duration) -> (InputSnapshot, Decision) {
        let mut snap = self.inputs.snapshot(now);
        snap.health.bus_off = self.bus_state == BusState::BusOff;
        snap.health.bus_error_passive = self.bus_state == BusState::ErrorPassive;
        snap.health.speed = Some(snap.meas.speed).filter(|v| v.is_finite());
        snap.health.gcs_link_lost = self.link_lost;
        snap.health.overrun_fault =
            self.overrun_fault_count > 0 && self.consecutive_overruns >= self.overrun_fault_count;
        self.last_health = snap.health;

        // Arm switch (rising edge) and the demo's one-shot auto-arm.
        let arm_switch = snap.pedals.arm;
        if (arm_switch && !self.arm_switch_last)
            || (self.auto_arm && self.sup.state() == SupState::Standby)
        {
            let (res, _) = self.sup.request(now, Request::Arm, &snap.health);
            if res.is_ok() {
                self.auto_arm = false;
            }
        }
        // While the pedal node is not fresh its switches read as off; a node that comes back
        // with the arm switch held must not look like a rising edge: the switch has to be seen
        // off, from a fresh node, before it arms.
        self.arm_switch_last =
            arm_switch || snap.health.pedals != crate::supervisor::Freshness::Fresh;

        let decision = self.sup.update(now, &snap.health);
        if let Some(r) = decision.new_fault {
            self.log_fault(r);
        }
        if decision.state == SupState::EStop {
            // An e-stop ends the demo's one-shot auto-arm for good: a reset goes to Standby and
            // stays there until someone arms.
            self.auto_arm = false;
        }
        if decision.motors_enabled && self.last_state != SupState::Armed {
            // A fresh start for every arming: no adapted weights or integrators from before.
            self.ctrl.reset();
            self.speed_loop.reset();
            self.speed_ref.reset(0.0);
        }
        (snap, decision)
    }

    /// The controller's torques through the limiter while armed; zero (and the limiter reset)
    /// otherwise. Also the controller's own torques, before the limiter.
    fn control(
        &mut self,
        armed: bool,
        snap: &InputSnapshot,
        reference: &Reference,
        dt: f64,
    ) -> ([f64; 2], Internals, [f64; 2]) {
        if armed {
            let meas: Measurement = snap.meas;
            let tq = self.ctrl.step(&meas, reference, dt);
            let raw = [tq.left, tq.right];
            (self.limiter.apply(raw, dt), self.ctrl.internals(), raw)
        } else {
            (self.limiter.off(), Internals::default(), [0.0; 2])
        }
    }

    /// Write: both wheel commands, then GW_STATE at its cycle time (or at once on a state
    /// change). Returns the frames that failed and the performance-clock instant after the
    /// wheel commands (the end of the cycle's latency).
    fn write(
        &mut self,
        now: Duration,
        decision: &Decision,
        cmd: [f64; 2],
        refs: &CycleRefs,
        sink: &mut dyn FnMut(CanFrame) -> bool,
    ) -> (u32, Duration) {
        let mut tx_failed = 0u32;
        let mut send = |f: Result<CanFrame, EncodeFailed>,
                        sink: &mut dyn FnMut(CanFrame) -> bool| match f {
            Ok(frame) => {
                if sink(frame) {
                    true
                } else {
                    tx_failed += 1;
                    false
                }
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot encode a frame");
                tx_failed += 1;
                false
            }
        };
        let mut sent = 0u64;
        for f in self.outputs.wheel_commands(decision.motors_enabled, cmd) {
            sent += u64::from(send(f, sink));
        }
        let perf_end = self.perf.now();
        let state_due = self.last_state_tx.is_none_or(|last| {
            now.saturating_sub(last) + Duration::from_micros(100) >= self.outputs.state_cycle()
        }) || decision.state != self.last_state;
        if state_due {
            let hr = if refs.heading.is_finite() {
                refs.heading
            } else {
                0.0
            };
            let vr = if refs.v_ref.is_finite() {
                refs.v_ref
            } else {
                0.0
            };
            sent += u64::from(send(
                self.outputs
                    .state(decision.state, decision.fault_code, vr, hr),
                sink,
            ));
            self.last_state_tx = Some(now);
        }
        self.frames_tx += sent;
        self.tx_errors += u64::from(tx_failed);
        self.last_state = decision.state;
        (tx_failed, perf_end)
    }

    /// The next fallback deadline: a period and the slack after a triggered cycle; after a
    /// deadline cycle, the next absolute deadline.
    fn schedule_next(&mut self, now: Duration, trigger_at: Option<Duration>) {
        self.next_deadline = Some(match trigger_at {
            Some(a) => a + self.period + self.slack,
            None => {
                let served = self.next_deadline.unwrap_or(now);
                if now < served {
                    // A timeout's cycle, ahead of the periodic deadline: that one stays due.
                    served
                } else {
                    // Absolute deadlines: the next one counts from the one just served, not
                    // from now (no drift); deadlines missed by more than a period are skipped.
                    let mut next = served + self.period;
                    while next <= now {
                        next += self.period;
                    }
                    next
                }
            }
        });
    }

    /// Writes zero torque and disabled motors (and GW_STATE in EStop) now: the shutdown path
    /// (SIGINT / SIGTERM) and the last frames of every run.
    pub fn shutdown_frames(
        &mut self,
        now: Duration,
        sink: &mut dyn FnMut(CanFrame) -> bool,
    ) -> u32 {
        self.sup.shutdown(now);
        self.limiter.off();
        let mut ok = 0;
        for f in self.outputs.wheel_commands(false, [0.0; 2]) {
            if let Ok(f) = f
                && sink(f)
            {
                ok += 1;
            }
        }
        if let Ok(f) = self
            .outputs
            .state(SupState::EStop, FaultCode::EstopRequest, 0.0, 0.0)
            && sink(f)
        {
            ok += 1;
        }
        self.frames_tx += u64::from(ok);
        ok
    }

    /// When the vehicle was first armed (the references' time origin in real-time demos).
    pub fn ref_origin(&self) -> Option<Duration> {
        self.ref_t0
    }

    /// The supervisor state.
    pub fn state(&self) -> SupState {
        self.sup.state()
    }

    /// The fault code in force.
    pub fn fault_code(&self) -> FaultCode {
        self.sup.fault_code()
    }

    /// Faults recorded so far (the first [`FAULT_LOG_CAPACITY`]).
    pub fn faults(&self) -> &[FaultRecord] {
        &self.faults
    }

    /// The last cycle's report.
    pub fn last(&self) -> Option<&CycleReport> {
        self.last.as_ref()
    }

    /// Timing statistics.
    pub fn timing(&self) -> &CycleTiming {
        &self.timing
    }

    /// Receive-side counters.
    pub fn input_counters(&self) -> InputCounters {
        self.inputs.counters()
    }

    /// Frames sent and frames that could not be sent.
    pub fn tx_counters(&self) -> (u64, u64) {
        (self.frames_tx, self.tx_errors)
    }

    /// The controller's name.
    pub fn controller_name(&self) -> &'static str {
        self.ctrl.name()
    }

    /// The gains preset the controller was built from (`[controller] preset`).
    pub fn preset(&self) -> crate::controllers::Preset {
        self.preset
    }

    /// Counts an overrun detected by the driver (a cycle started more than a period late).
    pub fn count_overrun(&mut self) {
        self.timing.count_overrun();
    }
}

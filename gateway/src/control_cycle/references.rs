//! A cycle's references: the heading reference (the scenario's form, or a ground station's
//! setpoint), the bounded speed reference and the outer speed loop's tilt reference.

use std::time::Duration;

use wipcar_controller::{HeadingFilter, Reference};

use super::ControlCore;
use crate::inputs::InputSnapshot;
use crate::supervisor::{Decision, SupState};

/// Where the speed reference comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpeedSource {
    /// The pedals, through the bounded speed reference and the outer speed loop (a vehicle).
    Pedals,
    /// A fixed speed through the outer loop (a scenario's `reference.speed`).
    Fixed(f64),
    /// No outer loop: the tilt reference is `tilt_ref` (the paper's setting: velocity is
    /// internal dynamics).
    Off {
        /// alpha_d, rad.
        tilt_ref: f64,
    },
}

/// theta_d(t) = offset + rate t + amplitude sin(frequency t) (the scenario's form), either
/// absolute (`from_arming` false: a scenario's reference, in the simulated vehicle's frame, on
/// the references' time) or taken at arming (`from_arming` true: the service `run`).
///
/// Taken at arming, theta_d(t) = theta_arm + offset + rate (t - t_arm) + amplitude
/// sin(frequency (t - t_arm)), with theta_arm the heading at the instant the supervisor armed
/// and t_arm that instant, anew at every arming; before arming (and while not armed) it is the
/// current heading plus `offset`, what arming now would take. The heading is a running
/// estimate (the measured heading corrected by the integrated yaw rate, time constant 0.5 s),
/// not the one IMU sample of the arm instant: with the simulator's heading noise (5 % of the
/// heading) one sample was 0.18 rad off where the car stood, and the car turned there. Why: a
/// vehicle's IMU heading has no fixed origin (a gyro integrated from power-up, or a compass
/// that points wherever the car was parked), so an absolute reference from the configuration
/// could be anything up to pi from where the driver armed, and the car would swing round at
/// arming. With the reference taken at arming the car holds the heading it was armed at, and
/// `offset` is a deliberate turn from there (approached at the controllers' bounded turn rate,
/// see `wipcar_controller::heading_error_limited`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadingRef {
    /// rad.
    pub offset: f64,
    /// rad/s.
    pub rate: f64,
    /// rad.
    pub amplitude: f64,
    /// rad/s.
    pub frequency: f64,
    /// Relative to the heading measured at arming, on the time since arming (see above).
    pub from_arming: bool,
}

impl HeadingRef {
    /// (theta_d, its rate, its acceleration) at t seconds.
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        let (s, c) = (self.frequency * t).sin_cos();
        (
            self.offset + self.rate * t + self.amplitude * s,
            self.rate + self.amplitude * self.frequency * c,
            -self.amplitude * self.frequency * self.frequency * s,
        )
    }
}

/// Time constant of the heading estimate a reference taken at arming starts from, s: the
/// controllers' default heading filter (a gyro-corrected blend, so one noisy IMU sample at the
/// arm instant does not become the heading the car then holds).
const ARM_HEADING_FILTER_S: f64 = 0.5;

/// The origin of a heading reference taken at arming: a running heading estimate (the
/// measured heading blended with the integrated yaw rate, [`HeadingFilter`]) and the instant
/// and estimate of the latest arming.
#[derive(Debug, Clone, Copy)]
pub(super) struct HeadingOrigin {
    estimate: HeadingFilter,
    arm: Option<(Duration, f64)>,
}

impl HeadingOrigin {
    pub(super) fn new() -> Self {
        HeadingOrigin {
            estimate: HeadingFilter::new(ARM_HEADING_FILTER_S),
            arm: None,
        }
    }
}

/// A ground-station setpoint in force (when remote driving is allowed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RemoteDrive {
    /// Speed, m/s.
    pub speed: f64,
    /// Absolute heading, rad, or a turn rate.
    pub heading: RemoteHeading,
}

/// Remote heading command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RemoteHeading {
    /// Hold this heading, rad.
    Absolute(f64),
    /// Turn at this rate, rad/s.
    Rate(f64),
}

/// One cycle's references.
#[derive(Debug, Clone, Copy)]
pub(super) struct CycleRefs {
    /// What the controller follows.
    pub(super) reference: Reference,
    /// The speed reference, m/s (NaN without an outer loop).
    pub(super) v_ref: f64,
    /// The heading reference sent in GW_STATE, rad.
    pub(super) heading: f64,
    /// The reference time, s.
    pub(super) ref_t: f64,
}

impl ControlCore {
    /// theta_d and its two derivatives from the configured [`HeadingRef`] (before a remote
    /// setpoint): absolute on the references' time `ref_t`, or taken at arming (the heading
    /// estimate and the instant of the latest arming recorded here, at the cycle the supervisor
    /// arms; the estimate runs every cycle, `dt` apart).
    fn heading_reference(
        &mut self,
        now: Duration,
        armed: bool,
        snap: &InputSnapshot,
        ref_t: f64,
        dt: f64,
    ) -> (f64, f64, f64) {
        let href = self.opts.heading_ref;
        if !href.from_arming {
            return href.at(ref_t);
        }
        let o = &mut self.heading_origin;
        // Only usable IMU samples feed the estimate: before the first IMU_YAW (or while the IMU
        // is stale, initialising or faulty) the measured heading is no heading at all (0.0),
        // and an estimate seeded from it would creep towards the real one for a filter time
        // constant, so an arming soon after would take a wrong reference. Without a usable
        // sample the estimate starts again from the next one.
        let imu_ok =
            snap.health.imu == crate::supervisor::Freshness::Fresh && !snap.health.imu_status_fault;
        let estimate = if imu_ok {
            o.estimate
                .update(snap.meas.heading, snap.meas.heading_rate, dt)
        } else {
            o.estimate.reset();
            snap.meas.heading
        };
        if armed && self.last_state != SupState::Armed {
            o.arm = Some((now, estimate));
        }
        match o.arm {
            Some((t_arm, theta_arm)) if armed => {
                let (h, hd, hdd) = href.at(now.saturating_sub(t_arm).as_secs_f64());
                (theta_arm + h, hd, hdd)
            }
            _ => (estimate + href.at(0.0).0, 0.0, 0.0),
        }
    }

    /// The heading reference (scenario or remote), the bounded speed reference and, while
    /// armed, the outer speed loop's tilt reference.
    pub(super) fn references(
        &mut self,
        now: Duration,
        decision: &Decision,
        snap: &InputSnapshot,
        dt: f64,
    ) -> CycleRefs {
        let armed = decision.motors_enabled;
        if armed && self.ref_t0.is_none() {
            self.ref_t0 = Some(now);
        }
        let ref_t = if self.opts.ref_time_from_arming {
            self.ref_t0
                .map_or(0.0, |t0| now.saturating_sub(t0).as_secs_f64())
        } else {
            now.as_secs_f64()
        };
        let (mut h, mut hd, mut hdd) = self.heading_reference(now, armed, snap, ref_t, dt);
        let mut speed_target = match self.opts.speed_source {
            SpeedSource::Fixed(v) => Some(v),
            SpeedSource::Pedals => None,
            SpeedSource::Off { .. } => None,
        };
        if let Some(rd) = self.remote {
            speed_target = Some(rd.speed);
            match rd.heading {
                RemoteHeading::Absolute(a) => {
                    (h, hd, hdd) = (a, 0.0, 0.0);
                    self.remote_heading = a;
                }
                RemoteHeading::Rate(r) => {
                    self.remote_heading += r * dt;
                    (h, hd, hdd) = (self.remote_heading, r, 0.0);
                }
            }
        }
        let to_zero = decision.speed_to_zero || self.link_lost || !armed;
        let v_ref = match (self.opts.speed_source, speed_target) {
            (SpeedSource::Off { .. }, None) => f64::NAN,
            (_, Some(v)) if !to_zero => self.speed_ref.step_toward(v, dt),
            _ => self
                .speed_ref
                .step(snap.pedals.accel, snap.pedals.decel, to_zero, dt),
        };
        let mut reference = Reference {
            heading: h,
            heading_rate: hd,
            heading_accel: hdd,
            ..Reference::default()
        };
        match self.opts.speed_source {
            SpeedSource::Off { tilt_ref } if speed_target.is_none() => reference.tilt = tilt_ref,
            _ if armed => {
                reference = self.speed_loop.step(v_ref, snap.meas.speed, reference, dt);
            }
            _ => {}
        }
        CycleRefs {
            reference,
            v_ref,
            heading: h,
            ref_t,
        }
    }
}

//! A wall-clock step must not hide a timeout (issue 13, item 4).
//!
//! SocketCAN's kernel stamps frames with the wall clock (`SO_TIMESTAMPNS`, `CLOCK_REALTIME`),
//! which steps when it is set: NTP at boot on a vehicle computer without an RTC, an operator's
//! `date -s`. The transport therefore takes each frame's receive time from the monotonic clock
//! at the read and keeps the kernel's stamp apart (`wipcar_drivers::socketcan::stamp`). Here the
//! simulated vehicle's frames go through that same stamping function with kernel stamps a
//! 10 s wall-clock step away from the truth, then into the control core exactly as the control
//! thread hands them over (`on_frame` with the frame's receive time, then a cycle triggered at
//! it). The IMU's freshness, its timeout and the fallback deadline must come out as if there
//! had been no step. (With the kernel stamp mapped onto the gateway's clock, as before this
//! test, a step forward kept the IMU fresh for 10 s after it went silent, and a step back made
//! a live IMU look 10 s stale.)
#![allow(clippy::unwrap_used)]

use std::time::{Duration, SystemTime};

use wipcar_dbc::CanFrame;
use wipcar_gateway::control_cycle::ControlCore;
use wipcar_gateway::lab::demo;
use wipcar_gateway::supervisor::FaultCause;
use wipcar_sim_ecu::scenario::Node;
use wipcar_sim_ecu::vehicle::Vehicle;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

/// The demo's IMU timeout, control period and fallback slack (half a period).
const IMU_TIMEOUT: Duration = Duration::from_millis(10);
const PERIOD: Duration = Duration::from_millis(2);
const SLACK: Duration = Duration::from_millis(1);
/// How long after the kernel's stamp the driver reads a frame.
const READ_DELAY: Duration = Duration::from_micros(40);

/// A wall clock that runs with the monotonic one and steps by `step_s` seconds (forward if
/// positive) at monotonic time `at`.
struct Wall {
    origin: SystemTime,
    at: Duration,
    step_s: i64,
}

impl Wall {
    fn at(&self, mono: Duration) -> SystemTime {
        let t = self.origin + mono;
        if mono < self.at {
            t
        } else if self.step_s >= 0 {
            t + Duration::from_secs(self.step_s.unsigned_abs())
        } else {
            t - Duration::from_secs(self.step_s.unsigned_abs())
        }
    }
}

struct Outcome {
    /// The last IMU frame fed, by its receive time.
    last_imu: Duration,
    /// The first IMU timeout fault's detection time, if any.
    imu_fault: Option<Duration>,
    /// The state at every cycle, with its time.
    states: Vec<(Duration, &'static str)>,
    /// The kernel stamps' offset from the receive times seen (wall - mono - origin), s: proof
    /// that the frames did carry the stepped stamps.
    kernel_offsets_s: Vec<i64>,
}

/// Runs the paper's scenario on the demo's core until `end`, IMU frames dropped from `imu_cut`
/// on, every frame stamped as the SocketCAN transport stamps it under the wall clock `wall`.
fn run(wall: &Wall, imu_cut: Duration, end: Duration) -> Outcome {
    let scenario = demo::load_scenario(None).unwrap();
    let db = demo::load_dbc(None).unwrap();
    let cfg = demo::demo_config(
        &scenario,
        "inproc",
        wipcar_controller::ControllerKind::NeuralAdaptive,
    );
    let mut core: ControlCore =
        demo::build_core(&cfg, &db, demo::demo_core_options(&scenario, &cfg)).unwrap();
    let mut vehicle = Vehicle::new(&db, &scenario).unwrap();
    assert_eq!(core.period(), PERIOD, "the demo's control period");

    let mut out = Vec::with_capacity(64);
    let mut cmds: Vec<(CanFrame, Duration)> = Vec::with_capacity(64);
    let mut o = Outcome {
        last_imu: Duration::ZERO,
        imu_fault: None,
        states: Vec::new(),
        kernel_offsets_s: Vec::new(),
    };
    core.start(ms(0));
    let mut t = Duration::ZERO;
    while t < end {
        t = vehicle.next_due().min(core.deadline().unwrap());
        for (f, at) in cmds.drain(..) {
            vehicle.receive(&f, at);
        }
        out.clear();
        vehicle.advance_to(t, &mut out).unwrap();
        let mut ran = false;
        for e in &out {
            if e.node == Node::Imu && e.at >= imu_cut {
                continue;
            }
            // The kernel stamps the frame when it arrives (on the wall clock); the driver reads
            // it READ_DELAY later and reads both clocks.
            let read_at = e.at + READ_DELAY;
            let rx =
                wipcar_drivers::socketcan::stamp(e.frame, read_at, wall.at(e.at), wall.at(read_at));
            let kernel = rx.kernel.unwrap();
            assert_eq!(rx.timestamp, read_at, "the receive time is the read's");
            let off = match kernel.wall.duration_since(wall.origin + e.at) {
                Ok(d) => i64::try_from(d.as_secs()).unwrap(),
                Err(d) => -i64::try_from(d.duration().as_secs()).unwrap(),
            };
            if o.kernel_offsets_s.last() != Some(&off) {
                o.kernel_offsets_s.push(off);
            }
            if e.node == Node::Imu {
                o.last_imu = o.last_imu.max(rx.timestamp);
            }
            // As the control thread does: the frame at its receive time, a cycle at once.
            if core.on_frame(&rx.frame, rx.timestamp) {
                let r = core.cycle(rx.timestamp, Some(rx.timestamp), &mut |f| {
                    cmds.push((f, rx.timestamp));
                    true
                });
                o.states.push((rx.timestamp, r.decision.state.name()));
                // The fallback deadline follows the frame's receive time, not its kernel stamp.
                let d = core.deadline().unwrap();
                assert!(
                    d > rx.timestamp && d <= rx.timestamp + PERIOD + SLACK,
                    "deadline {d:?} after a frame received at {:?}",
                    rx.timestamp
                );
                ran = true;
            }
        }
        if !ran && core.deadline().is_some_and(|d| d <= t) {
            let r = core.cycle(t, None, &mut |f| {
                cmds.push((f, t));
                true
            });
            o.states.push((t, r.decision.state.name()));
        }
    }
    o.imu_fault = core
        .faults()
        .iter()
        .find(|f| f.cause == FaultCause::ImuTimeout)
        .map(|f| f.t);
    o
}

fn wall(at: Duration, step_s: i64) -> Wall {
    Wall {
        // Any wall time far from the epoch will do; a fixed one keeps the test reproducible.
        origin: SystemTime::UNIX_EPOCH + Duration::from_secs(1_800_000_000),
        at,
        step_s,
    }
}

#[test]
fn a_step_forward_does_not_keep_a_silent_imu_fresh() {
    // The wall clock jumps 10 s ahead at 0.9 s; from then on every frame's kernel stamp is 10 s
    // in the future. The IMU goes silent at 1 s.
    let cut = ms(1000);
    let o = run(&wall(ms(900), 10), cut, ms(1100));
    assert_eq!(o.kernel_offsets_s, [0, 10], "the frames carried the step");
    assert!(
        o.last_imu < cut + READ_DELAY && o.last_imu >= cut - PERIOD,
        "{:?}",
        o.last_imu
    );
    let armed_before = o
        .states
        .iter()
        .filter(|(t, _)| *t > ms(500) && *t <= o.last_imu)
        .all(|(_, s)| *s == "armed");
    assert!(armed_before, "armed up to the silence: {:?}", o.states);
    // The timeout is seen at the last frame's receive time + the timeout (+1 us: stale is
    // strictly later), not 10 s later.
    assert_eq!(
        o.imu_fault,
        Some(o.last_imu + IMU_TIMEOUT + Duration::from_micros(1)),
        "IMU timeout, last IMU frame received at {:?}",
        o.last_imu
    );
}

#[test]
fn a_step_back_does_not_make_a_live_imu_stale_nor_delay_its_timeout() {
    // The wall clock jumps 10 s back at 0.5 s: every later kernel stamp lies 10 s in the past.
    // The IMU talks on until 1 s, so nothing may fault before; then its silence is seen at its
    // timeout.
    let cut = ms(1000);
    let o = run(&wall(ms(500), -10), cut, ms(1100));
    assert_eq!(o.kernel_offsets_s, [0, -10], "the frames carried the step");
    let before: Vec<_> = o
        .states
        .iter()
        .filter(|(t, s)| *t > ms(300) && *t <= o.last_imu && *s != "armed")
        .collect();
    assert!(
        before.is_empty(),
        "not armed while the IMU talked: {before:?}"
    );
    assert_eq!(
        o.imu_fault,
        Some(o.last_imu + IMU_TIMEOUT + Duration::from_micros(1)),
        "IMU timeout, last IMU frame received at {:?}",
        o.last_imu
    );
}

#[test]
fn without_a_step_the_same_run_faults_at_the_same_time() {
    // The reference: the two runs above end exactly as a run without any step.
    let cut = ms(1000);
    let o = run(&wall(ms(900), 0), cut, ms(1100));
    assert_eq!(o.kernel_offsets_s, [0]);
    assert_eq!(
        o.imu_fault,
        Some(o.last_imu + IMU_TIMEOUT + Duration::from_micros(1))
    );
}

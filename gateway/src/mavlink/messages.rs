//! Telemetry messages built from a [`TelemetrySnapshot`].
//!
//! Conventions: MAVLink angles are NED (yaw positive clockwise seen from above, compass
//! heading), the vehicle's heading `theta` is positive counter-clockwise; so ATTITUDE.yaw =
//! wrap(-theta) and yawspeed = -omega, and LOCAL_POSITION_NED has x = odometry forward (north =
//! the heading at start), y = -odometry left (east). ATTITUDE.pitch is the tilt `alpha` as the
//! controller sees it and pitchspeed its rate; roll is 0.

use std::f64::consts::{PI, TAU};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::*;

use super::interface::{NodeHealth, SupState, TelemetrySnapshot};

/// What the service adds to the snapshot for SYS_STATUS.
#[derive(Debug, Clone, Copy, Default)]
pub struct LinkHealth {
    /// Telemetry frames dropped on slow or dead links, per 10 000 sent (MAVLink's unit).
    pub drop_rate: u16,
    /// Received frames that failed to decode or were refused.
    pub errors: u16,
}

fn ms(t: Duration) -> u32 {
    t.as_millis() as u32
}

/// `theta` (counter-clockwise) to NED yaw in (-pi, pi].
pub fn ned_yaw(theta: f64) -> f64 {
    let y = (-theta).rem_euclid(TAU);
    if y > PI { y - TAU } else { y }
}

/// HEARTBEAT: ground rover, generic autopilot, armed flag and system_status from the state;
/// custom_mode = the supervisor state's DBC code.
pub fn heartbeat(s: &TelemetrySnapshot, remote_driving: bool) -> MavMessage {
    let mut mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if s.state == SupState::Armed {
        mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    if remote_driving {
        mode |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: u32::from(s.state.raw()),
        mavtype: MavType::MAV_TYPE_GROUND_ROVER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: mode,
        system_status: system_status(s.state),
        mavlink_version: 3,
    })
}

/// MAV_STATE for a supervisor state.
pub fn system_status(state: SupState) -> MavState {
    match state {
        SupState::Init => MavState::MAV_STATE_BOOT,
        SupState::Standby => MavState::MAV_STATE_STANDBY,
        SupState::Armed => MavState::MAV_STATE_ACTIVE,
        SupState::Fault => MavState::MAV_STATE_CRITICAL,
        SupState::EStop => MavState::MAV_STATE_EMERGENCY,
    }
}

/// SYS_STATUS: IMU = gyro + accelerometer + AHRS, wheels = motor outputs, pedals = RC receiver
/// (the manual input), controller = rate/attitude/yaw control, pre-arm check = arming checks.
/// present = configured, enabled = seen (control: armed), healthy = fresh and E2E-valid;
/// pre-arm healthy = the supervisor's arming checks pass now, or armed.
pub fn sys_status(s: &TelemetrySnapshot, link: LinkHealth) -> MavMessage {
    type F = MavSysStatusSensor;
    let imu = F::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | F::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | F::MAV_SYS_STATUS_AHRS;
    let motors = F::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
    let pedals = F::MAV_SYS_STATUS_SENSOR_RC_RECEIVER;
    let control = F::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | F::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | F::MAV_SYS_STATUS_SENSOR_YAW_POSITION;
    let prearm = F::MAV_SYS_STATUS_PREARM_CHECK;
    let present = imu | motors | pedals | control | prearm;
    let n = &s.nodes;
    let both = |f: fn(NodeHealth) -> bool| f(n.wheel_left) && f(n.wheel_right);
    let mut enabled = prearm;
    let mut health = F::empty();
    if n.imu.seen {
        enabled |= imu;
    }
    if n.imu.healthy() {
        health |= imu;
    }
    if both(|h| h.seen) {
        enabled |= motors;
    }
    if both(NodeHealth::healthy) && !s.bus_off {
        health |= motors;
    }
    if n.pedals.seen {
        enabled |= pedals;
    }
    if n.pedals.healthy() {
        health |= pedals;
    }
    if s.state == SupState::Armed {
        enabled |= control;
    }
    if !matches!(s.state, SupState::Fault | SupState::EStop) {
        health |= control;
    }
    // MAVLink: the pre-arm check bit is healthy while armed.
    if s.arming_checks_ok || s.state == SupState::Armed {
        health |= prearm;
    }
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: enabled,
        onboard_control_sensors_health: health,
        load: (s.loop_stats.load.clamp(0.0, 1.0) * 1000.0) as u16,
        voltage_battery: u16::MAX,
        current_battery: -1,
        drop_rate_comm: link.drop_rate,
        errors_comm: link.errors,
        errors_count1: s.loop_stats.overruns.min(u64::from(u16::MAX)) as u16,
        // The CAN controller: 0 error-active, 1 error-passive, 2 bus-off.
        errors_count2: if s.bus_off {
            2
        } else {
            u16::from(s.bus_error_passive)
        },
        errors_count3: 0,
        errors_count4: 0,
        battery_remaining: -1,
    })
}

/// ATTITUDE: pitch = tilt, yaw = NED heading, rates.
pub fn attitude(s: &TelemetrySnapshot) -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: ms(s.time),
        roll: 0.0,
        pitch: s.tilt as f32,
        yaw: ned_yaw(s.heading) as f32,
        rollspeed: 0.0,
        pitchspeed: s.tilt_rate as f32,
        yawspeed: (-s.yaw_rate) as f32,
    })
}

/// VFR_HUD: ground speed |v|, compass heading in degrees, throttle = acceleration pedal %.
pub fn vfr_hud(s: &TelemetrySnapshot) -> MavMessage {
    let deg = ned_yaw(s.heading).to_degrees().rem_euclid(360.0).round() as i16 % 360;
    MavMessage::VFR_HUD(VFR_HUD_DATA {
        airspeed: 0.0,
        groundspeed: s.speed.abs() as f32,
        alt: 0.0,
        climb: 0.0,
        heading: deg,
        throttle: (s.accel_pedal.clamp(0.0, 1.0) * 100.0).round() as u16,
    })
}

/// LOCAL_POSITION_NED from odometry.
pub fn local_position(s: &TelemetrySnapshot) -> MavMessage {
    let (sin, cos) = s.heading.sin_cos();
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: ms(s.time),
        x: s.odom_x as f32,
        y: (-s.odom_y) as f32,
        z: 0.0,
        vx: (s.speed * cos) as f32,
        vy: (-s.speed * sin) as f32,
        vz: 0.0,
    })
}

/// ACTUATOR_OUTPUT_STATUS: `actuator[0]` = left torque, `actuator[1]` = right torque, N m.
pub fn actuator_output(s: &TelemetrySnapshot) -> MavMessage {
    let mut actuator = [0.0f32; 32];
    actuator[0] = s.torque_left as f32;
    actuator[1] = s.torque_right as f32;
    MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
        time_usec: s.time.as_micros() as u64,
        active: 2,
        actuator,
    })
}

/// The NAMED_VALUE_FLOAT names, in the order [`named_values`] sends them.
pub const NAMED_VALUES: [&str; 8] = [
    "err_head",
    "err_tilt",
    "err_speed",
    "wn_head",
    "wn_tilt",
    "loop_load",
    "speed_ref",
    "head_ref",
];

/// NAMED_VALUE_FLOAT for the controller's internals (names of [`NAMED_VALUES`], at most 10
/// characters).
pub fn named_values(s: &TelemetrySnapshot) -> [MavMessage; 8] {
    let c = &s.controller;
    let v = [
        c.heading_error,
        c.tilt_error,
        c.speed_error,
        c.weight_norm_heading,
        c.weight_norm_tilt,
        s.loop_stats.load,
        s.speed_ref,
        s.heading_ref,
    ];
    std::array::from_fn(|i| {
        MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: ms(s.time),
            value: v[i] as f32,
            name: NAMED_VALUES[i].into(),
        })
    })
}

/// SYSTEM_TIME: wall clock and gateway time.
pub fn system_time(s: &TelemetrySnapshot) -> MavMessage {
    let unix = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64);
    MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
        time_unix_usec: unix,
        time_boot_ms: ms(s.time),
    })
}

/// AUTOPILOT_VERSION's message id.
pub const AUTOPILOT_VERSION_ID: u32 = 148;
/// PROTOCOL_VERSION's message id.
pub const PROTOCOL_VERSION_ID: u32 = 300;

/// Messages of services this vehicle does not offer, which ground stations request with
/// MAV_CMD_REQUEST_MESSAGE on every connect: COMPONENT_INFORMATION (395) and COMPONENT_METADATA
/// (397) of the component-information service (no metadata files: the parameters describe
/// themselves in the list), AVAILABLE_MODES (435) and CURRENT_MODE (436) of the standard-modes
/// service (the mode is the supervisor state in HEARTBEAT.custom_mode, not selectable).
pub const UNSUPPORTED_SERVICE_MESSAGES: [u32; 4] = [395, 397, 435, 436];

/// The vehicle's AUTOPILOT_VERSION.uid: FNV-1a (64 bit) over `"wipcar"`, `machine` (the
/// machine's identity, e.g. `/etc/machine-id`) and the system id; never 0 (0 means "no uid" to
/// ground stations). So two gateways differ when their machines or their system ids do, and one
/// gateway keeps its uid across restarts. `[telemetry] uid` replaces it.
pub fn vehicle_uid(system_id: u8, machine: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in b"wipcar".iter().chain(machine).chain(&[system_id]) {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h.max(1)
}

/// The protocol capabilities AUTOPILOT_VERSION claims, each one true of this vehicle:
/// MAVLink 2 (every frame sent is MAVLink 2); PARAM_ENCODE_C_CAST (every parameter is sent
/// as `MAV_PARAM_TYPE_REAL32` whose float is the value itself, integers included, which is
/// the C-cast encoding; the bytewise one would put an integer's bits in the float); COMMAND_INT
/// (COMMAND_INT is handled exactly as COMMAND_LONG); FLIGHT_TERMINATION (DO_FLIGHTTERMINATION
/// is the emergency stop); SET_POSITION_TARGET_LOCAL_NED only when remote driving is allowed
/// (otherwise those setpoints are ignored). Not claimed: missions (MISSION_INT, MISSION_FENCE,
/// MISSION_RALLY: the lists are empty and uploads refused), FTP, parameter unions.
pub fn capabilities(remote_driving: bool) -> MavProtocolCapability {
    type C = MavProtocolCapability;
    let mut c = C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | C::MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION;
    if remote_driving {
        c |= C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED;
    }
    c
}

/// AUTOPILOT_VERSION (on request): [`capabilities`], `uid`, version = the crate's.
pub fn autopilot_version(uid: u64, remote_driving: bool) -> MavMessage {
    let v = |s: &str| s.parse::<u32>().unwrap_or(0);
    let (major, minor, patch) = (
        v(env!("CARGO_PKG_VERSION_MAJOR")),
        v(env!("CARGO_PKG_VERSION_MINOR")),
        v(env!("CARGO_PKG_VERSION_PATCH")),
    );
    // MAVLink packs versions as major<<24 | minor<<16 | patch<<8 | type (255 = release).
    let version = (major << 24) | (minor << 16) | (patch << 8) | 255;
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: capabilities(remote_driving),
        uid,
        flight_sw_version: version,
        middleware_sw_version: version,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: [0; 8],
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
    })
}

/// PROTOCOL_VERSION (on request): MAVLink 2.0 only (version = min = max = 200: every frame
/// sent is MAVLink 2); the hashes are not known to the build (zeros). Deprecated in the XML, but
/// QGroundControl asks for it on connect to any autopilot but ArduPilot, and falls back to
/// MAVLink 1 when it gets no answer.
#[allow(deprecated)]
pub fn protocol_version() -> MavMessage {
    MavMessage::PROTOCOL_VERSION(PROTOCOL_VERSION_DATA {
        version: 200,
        min_version: 200,
        max_version: 200,
        spec_version_hash: [0; 8],
        library_version_hash: [0; 8],
    })
}

/// STATUSTEXT (text cut to 50 bytes at a character boundary).
pub fn status_text(severity: MavSeverity, text: &str) -> MavMessage {
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text[..end].into(),
    })
}

/// `text` in pieces of at most 50 bytes (STATUSTEXT's size), cut after a space when there is
/// one in the piece, at most `max` pieces (the last one cut short).
pub fn split_text(text: &str, max: usize) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = text;
    while !rest.is_empty() && out.len() < max {
        if rest.len() <= 50 {
            out.push(rest);
            break;
        }
        let mut end = 50;
        while !rest.is_char_boundary(end) {
            end -= 1;
        }
        let cut = rest[..end].rfind(' ').map_or(end, |i| i + 1);
        out.push(rest[..cut].trim_end());
        rest = &rest[cut..];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_is_ned() {
        assert!((ned_yaw(0.3) + 0.3).abs() < 1e-12);
        assert!((ned_yaw(-0.3) - 0.3).abs() < 1e-12);
        assert!((ned_yaw(TAU + 0.1) + 0.1).abs() < 1e-9);
        assert!(ned_yaw(-PI) <= PI && ned_yaw(-PI) > -PI);
    }

    #[test]
    fn heartbeat_flags() {
        let mut s = TelemetrySnapshot::default();
        let MavMessage::HEARTBEAT(h) = heartbeat(&s, false) else {
            panic!("heartbeat")
        };
        assert!(
            !h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        );
        assert_eq!(h.system_status, MavState::MAV_STATE_BOOT);
        s.state = SupState::Armed;
        let MavMessage::HEARTBEAT(h) = heartbeat(&s, true) else {
            panic!("heartbeat")
        };
        assert!(
            h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        );
        assert_eq!(h.mavtype, MavType::MAV_TYPE_GROUND_ROVER);
        assert_eq!(h.custom_mode, 2);
    }

    #[test]
    fn sys_status_reports_the_can_controllers_state() {
        let count2 = |passive: bool, off: bool| {
            let s = TelemetrySnapshot {
                bus_error_passive: passive,
                bus_off: off,
                ..TelemetrySnapshot::default()
            };
            let MavMessage::SYS_STATUS(m) = sys_status(&s, LinkHealth::default()) else {
                panic!("sys_status")
            };
            m.errors_count2
        };
        assert_eq!(count2(false, false), 0);
        assert_eq!(count2(true, false), 1, "error-passive");
        assert_eq!(count2(true, true), 2, "bus-off");
    }

    #[test]
    fn prearm_check_follows_the_arming_checks_and_is_healthy_while_armed() {
        let prearm = |state, ok| {
            let s = TelemetrySnapshot {
                state,
                arming_checks_ok: ok,
                ..TelemetrySnapshot::default()
            };
            let MavMessage::SYS_STATUS(m) = sys_status(&s, LinkHealth::default()) else {
                panic!("sys_status")
            };
            let f = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
            assert!(m.onboard_control_sensors_present.contains(f));
            assert!(m.onboard_control_sensors_enabled.contains(f));
            m.onboard_control_sensors_health.contains(f)
        };
        assert!(!prearm(SupState::Standby, false));
        assert!(prearm(SupState::Standby, true));
        assert!(
            prearm(SupState::Armed, false),
            "armed: the checks were passed"
        );
        assert!(!prearm(SupState::Fault, false));
    }

    #[test]
    fn uids_differ_per_system_id_and_machine_and_are_stable() {
        let a = vehicle_uid(1, b"0123456789abcdef");
        assert_eq!(a, vehicle_uid(1, b"0123456789abcdef"));
        assert_ne!(a, vehicle_uid(2, b"0123456789abcdef"));
        assert_ne!(a, vehicle_uid(1, b"fedcba9876543210"));
        assert_ne!(vehicle_uid(1, b""), 0);
    }

    #[test]
    fn long_texts_split_at_spaces() {
        let t = "arm/disarm: tilt 0.31 rad outside the arming window of 0.2 rad";
        let parts = split_text(t, 4);
        assert_eq!(
            parts,
            [
                "arm/disarm: tilt 0.31 rad outside the arming",
                "window of 0.2 rad"
            ]
        );
        assert_eq!(split_text("short", 4), ["short"]);
        assert_eq!(split_text(&"x".repeat(500), 4).len(), 4);
        assert!(split_text(&"é".repeat(60), 4).iter().all(|p| p.len() <= 50));
    }

    #[test]
    fn statustext_cut_on_char_boundary() {
        let t = "é".repeat(40);
        let MavMessage::STATUSTEXT(s) = status_text(MavSeverity::MAV_SEVERITY_INFO, &t) else {
            panic!("statustext")
        };
        assert_eq!(s.text.to_str().map(str::len), Ok(50));
    }
}

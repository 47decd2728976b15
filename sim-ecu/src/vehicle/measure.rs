//! The nodes' measurements: each sent message's values taken from the plant at its slot, with
//! the scenario's noise (one stream, drawn in a fixed order) and saturated to the DBC ranges.

use rand::RngExt;
use rand_distr::StandardNormal;

use super::messages::Payload;
use super::{Vehicle, dynamics, ns_to_secs};

impl Vehicle {
    fn noisy(&mut self, x: f64, floor: f64) -> f64 {
        let n: f64 = self.rng.sample(StandardNormal);
        x + self.scenario.noise.std_dev(x, floor) * n
    }

    /// Fills message `i`'s values from the plant at `slot` (noise drawn in a fixed order).
    pub(super) fn measure(&mut self, i: usize, slot: u64) {
        for k in 0..self.tx[i].payloads.len() {
            match self.tx[i].payloads[k] {
                Payload::ImuTilt {
                    tilt,
                    tilt_rate,
                    long_accel,
                    ..
                } => self.measure_tilt(i, [tilt, tilt_rate, long_accel]),
                Payload::ImuYaw {
                    heading, yaw_rate, ..
                } => self.measure_yaw(i, [heading, yaw_rate]),
                Payload::Wheel { .. } => self.measure_wheel(i, k),
                Payload::Pedals {
                    accel,
                    decel,
                    seat,
                    occupied,
                    estop,
                    arm,
                    ..
                } => self.measure_pedals(i, slot, [accel, decel, seat, occupied, estop, arm]),
            }
        }
        // Saturate to the DBC ranges (and keep NaN off the bus).
        let m = &mut self.tx[i];
        for ((v, lo), hi) in m.values.iter_mut().zip(&m.lo).zip(&m.hi) {
            *v = if v.is_nan() { 0.0 } else { v.clamp(*lo, *hi) };
        }
    }

    /// IMU_TILT: tilt, tilt rate, longitudinal acceleration (signal indices in that order).
    fn measure_tilt(&mut self, i: usize, [tilt, tilt_rate, long_accel]: [usize; 3]) {
        let (s, z) = (self.state, self.scenario.noise);
        let accel = if self.fallen {
            0.0
        } else {
            dynamics::derivatives(&self.params, &s, self.applied, self.disturbance).accel
        };
        let a = self.noisy(s.tilt, z.tilt_std);
        let b = self.noisy(s.tilt_rate, z.tilt_rate_std);
        let c = self.noisy(accel, 0.0);
        let v = &mut self.tx[i].values;
        v[tilt] = a;
        v[tilt_rate] = b;
        v[long_accel] = c;
    }

    /// IMU_YAW: heading (wrapped) and yaw rate.
    fn measure_yaw(&mut self, i: usize, [heading, yaw_rate]: [usize; 2]) {
        let (s, z) = (self.state, self.scenario.noise);
        let a = self.noisy(s.heading, z.heading_std);
        let b = self.noisy(s.heading_rate, z.yaw_rate_std);
        let v = &mut self.tx[i].values;
        v[heading] = a.rem_euclid(std::f64::consts::TAU);
        v[yaw_rate] = b;
    }

    /// WHEEL_x_STATUS (payload `k` of message `i`): speed, quantised encoder angle, the
    /// motor's torque, temperature, state and fault bits.
    fn measure_wheel(&mut self, i: usize, k: usize) {
        let Payload::Wheel {
            side,
            state,
            speed,
            pos,
            torque,
            temperature,
            faults,
        } = self.tx[i].payloads[k]
        else {
            return;
        };
        let (s, z) = (self.state, self.scenario.noise);
        let (wl, wr) = self.params.wheel_speeds(&s);
        let w = if side == 0 { wl } else { wr };
        let w = self.noisy(w, z.wheel_speed_std);
        let (d, r) = (self.params.track_width, self.params.wheel_radius);
        let sign = if side == 0 { -0.5 } else { 0.5 };
        let angle = (s.distance + sign * d * s.heading) / r - self.encoder_offset[side];
        let step = self.tx[i]
            .codec
            .signal(pos)
            .map(|sig| sig.factor())
            .unwrap_or(1.0);
        let counts_per_rev = (std::f64::consts::TAU / step).round();
        let counts = (angle.rem_euclid(std::f64::consts::TAU) / step)
            .floor()
            .rem_euclid(counts_per_rev);
        let m = &self.motors[side];
        let state_value = self.motor_state_value[side][usize::from(m.state().raw())];
        let bits = m.faults();
        let (applied, temp) = (m.applied(), m.temperature());
        let v = &mut self.tx[i].values;
        v[state] = state_value;
        v[speed] = w;
        v[pos] = counts * step;
        v[torque] = applied;
        v[temperature] = temp;
        for (k, on) in
            faults
                .iter()
                .zip([bits.overcurrent, bits.overtemp, bits.encoder, bits.watchdog])
        {
            v[*k] = f64::from(u8::from(on));
        }
    }

    /// PEDALS: the scenario's pedal point at `slot` (accel, decel, seat, occupied, estop, arm).
    fn measure_pedals(&mut self, i: usize, slot: u64, idx: [usize; 6]) {
        let [accel, decel, seat, occupied, estop, arm] = idx;
        let p = self.scenario.pedals_at(ns_to_secs(self.scenario_ns(slot)));
        let v = &mut self.tx[i].values;
        v[accel] = p.accel;
        v[decel] = p.decel;
        v[seat] = p.seat;
        v[occupied] = f64::from(u8::from(p.seat_occupied));
        v[estop] = f64::from(u8::from(p.estop));
        v[arm] = f64::from(u8::from(p.arm));
    }
}

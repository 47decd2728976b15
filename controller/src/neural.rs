//! The paper's neural-adaptive implicit controller (Sec. III), made fit for a sampled loop.
//!
//! Per channel (heading: output theta, input tau1; tilt: output alpha, input tau2 through the
//! coupling), with e = y - y_d and the filtered error r = e_dot + Lambda e:
//!
//! ```text
//! compensator   eta_dot = -a_c eta + r,        nu_dc = -k_c eta           (eq. 17, first order)
//! network       nu_nn   = W^T S(Z)                                       (eq. 20)
//! training      rho     = B^T P X = r + (P12/P11) eta,   X = [r, eta]     (eq. 22)
//! robust        nu_rb   = K rho / (|rho| + delta)        (eq. 23, X/||X|| smoothed)
//! pseudo-control nu     = -k_P r + [y_d_ddot - Lambda e_dot] + nu_dc - nu_nn - nu_rb (eq. 15)
//! inversion     u       = nu / b_hat                     (N^(u) = b_hat u = nu)
//! adaptation    W_dot   = Proj(W, S(Z) (gamma1 r + gamma2 (P12/P11) eta))  (eq. 22, ||W|| <= w_max)
//! ```
//!
//! The bracketed feed-forward (eq. 15's `Y_d^(3) - Upsilon [0 Lambda]^T` for this second-order
//! output: `Upsilon = [e, e_dot]`) is on with `feedforward`; `b_hat` is `input_gain` (1: u = nu,
//! the gains then in input units, N m or N; the paper preset: the nominal model's upright gain).
//! gamma1 and gamma2 are the paper's two gains per channel (gamma11, gamma12 heading; gamma31,
//! gamma32 tilt), read as Gamma acting on the two parts of X = [r, eta]: with gamma1 = gamma2 the
//! law is eq. (22) itself. P solves `A^T P + P A = -Q` for the augmented error dynamics in nu
//! units `A = [[-k_P, -k_c], [1, -a_c]]` (eq. 19) and is scaled to P11 = 1, so that Gamma keeps
//! the paper's meaning of a gain on `S r`. The control direction is assumed known (as the paper
//! assumes the relative degree): u = tau1 on the heading row, u = -tau2 on the tilt (a forward
//! push tilts the body back). Without the paper preset no model parameter enters, only the input
//! map's geometry.

use crate::computed_torque::ModelParams;
use crate::error::{ConfigError, non_negative, positive};
use crate::lyapunov::solve_lyapunov;
use crate::rbf::{GridAxis, RbfGrid};
use crate::regulator::{ControlLaw, Forces, Regulator};
use crate::types::{Geometry, Internals, Measurement, Reference};
use serde::{Deserialize, Serialize};

/// The gains and network of one channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveChannelConfig {
    /// k_P, proportional gain on r (N m per rad/s on the heading, N per rad/s on the tilt).
    pub kp: f64,
    /// Lambda, rad/s.
    pub lambda: f64,
    /// Gamma on the filtered error r in the training signal (the paper's gamma11 / gamma31).
    pub gamma: f64,
    /// Gamma on the compensator state's part (P12/P11) eta of the training signal (the
    /// paper's gamma12 / gamma32; equal to `gamma`: eq. (22) with a scalar Gamma).
    pub gamma_eta: f64,
    /// b_hat, the nominal input gain the pseudo-control is inverted with: u = nu / b_hat
    /// (1: u = nu, the gains in input units; the paper preset: the nominal model's upright
    /// gain, rad/s^2 per N m or per N).
    pub input_gain: f64,
    /// Add eq. (15)'s feed-forward y_d_ddot - Lambda e_dot to the pseudo-control.
    pub feedforward: bool,
    /// Initial value of every weight (the paper: 0.1).
    pub w0: f64,
    /// Projection bound on ||W|| (the weights never leave this ball).
    pub w_max: f64,
    /// Projection tolerance epsilon in (0, 1]: the projection starts acting at
    /// ||W|| = w_max / sqrt(1 + epsilon).
    pub projection_epsilon: f64,
    /// a_c, pole of the first-order compensator, 1/s (> 0).
    pub compensator_pole: f64,
    /// k_c, compensator output gain (0 switches the compensator off).
    pub compensator_gain: f64,
    /// K, the robust term's magnitude (0 switches it off).
    pub robust_gain: f64,
    /// delta, the boundary layer that smooths rho/|rho| (> 0).
    pub robust_width: f64,
    /// Diagonal of Q in the Lyapunov equation.
    pub q: [f64; 2],
    /// The network's input axes (ranges and node counts).
    pub axes: Vec<GridAxis>,
    /// Gaussian width as a multiple of the grid spacing.
    pub width_scale: f64,
}

impl AdaptiveChannelConfig {
    fn validate(&self, channel: &str) -> Result<(), ConfigError> {
        positive(&format!("{channel}.kp"), self.kp)?;
        positive(&format!("{channel}.lambda"), self.lambda)?;
        non_negative(&format!("{channel}.gamma"), self.gamma)?;
        non_negative(&format!("{channel}.gamma_eta"), self.gamma_eta)?;
        positive(&format!("{channel}.input_gain"), self.input_gain)?;
        positive(&format!("{channel}.w_max"), self.w_max)?;
        positive(
            &format!("{channel}.projection_epsilon"),
            self.projection_epsilon,
        )?;
        if self.projection_epsilon > 1.0 {
            return Err(ConfigError::Invalid {
                name: format!("{channel}.projection_epsilon"),
                reason: "must be <= 1",
                value: self.projection_epsilon,
            });
        }
        positive(
            &format!("{channel}.compensator_pole"),
            self.compensator_pole,
        )?;
        non_negative(
            &format!("{channel}.compensator_gain"),
            self.compensator_gain,
        )?;
        non_negative(&format!("{channel}.robust_gain"), self.robust_gain)?;
        positive(&format!("{channel}.robust_width"), self.robust_width)?;
        positive(&format!("{channel}.q[0]"), self.q[0])?;
        positive(&format!("{channel}.q[1]"), self.q[1])?;
        if !self.w0.is_finite() {
            return Err(ConfigError::Invalid {
                name: format!("{channel}.w0"),
                reason: "must be finite",
                value: self.w0,
            });
        }
        Ok(())
    }
}

/// The heading network's axes: Z1 = [theta_r_ddot, theta_r_dot, alpha, alpha_dot] on [-1, 1]^4
/// (the paper's input and ranges) with 2 x 4 x 2 x 2 = 32 nodes: four centres on the reference
/// rate, the input that actually spans its range in a turn, two on the others.
pub fn heading_axes() -> Vec<GridAxis> {
    vec![
        GridAxis::new(-1.0, 1.0, 2),
        GridAxis::new(-1.0, 1.0, 4),
        GridAxis::new(-1.0, 1.0, 2),
        GridAxis::new(-1.0, 1.0, 2),
    ]
}

/// The tilt network's axes: Z3 = [alpha_r_ddot, alpha_r_dot, r3, v, alpha, alpha_dot] over the
/// paper's ranges [-1,1] x [-0.1,0.1] x [-1,1] x [-3,3] x [-1,1] x [-1,1], 3^6 = 729 nodes.
pub fn tilt_axes() -> Vec<GridAxis> {
    vec![
        GridAxis::new(-1.0, 1.0, 3),
        GridAxis::new(-0.1, 0.1, 3),
        GridAxis::new(-1.0, 1.0, 3),
        GridAxis::new(-3.0, 3.0, 3),
        GridAxis::new(-1.0, 1.0, 3),
        GridAxis::new(-1.0, 1.0, 3),
    ]
}

/// Configuration of [`NeuralAdaptive`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeuralAdaptiveConfig {
    /// The input map's geometry.
    pub geometry: Geometry,
    /// Per-wheel torque limit, N m (the motors' rating).
    pub torque_limit: f64,
    /// Heading channel (tau1).
    pub heading: AdaptiveChannelConfig,
    /// Tilt channel (tau2).
    pub tilt: AdaptiveChannelConfig,
    /// Time constant of the heading complementary filter, s (0 = use the raw heading).
    pub heading_filter_s: f64,
    /// Bound on the heading error the law sees, rad: a reference further away is approached
    /// at about `heading.lambda` x this (see `heading_error_limited`).
    pub max_heading_error: f64,
}

impl NeuralAdaptiveConfig {
    /// [`NeuralAdaptiveConfig::paper_for`] the paper's Sec. IV vehicle.
    pub fn paper() -> Self {
        Self::paper_for(&ModelParams::default())
    }

    /// What the paper prints, for the vehicle `model`: its Sec. IV gains k1P = 200,
    /// Lambda1 = 5, k2P = 6000, Lambda2 = 10, gamma11 = gamma12 = 3000, gamma31 = gamma32 = 3500,
    /// W(0) = 0.1; eq. (15)'s feed-forward; the inversion with the nominal input gain of `model`
    /// upright (1 / m11(0) on the heading, c / det on the tilt), so that the closed loop is
    /// eq. (16)'s r_dot = -k_P r + ... with its poles at -k_P = -200 and -6000 1/s. These are
    /// continuous-time gains: they need a fine step and no delay (see `docs/controller.md`).
    /// The rest (compensator, robust term, projection) is the defaults', in nu units.
    pub fn paper_for(model: &ModelParams) -> Self {
        let mut c = NeuralAdaptiveConfig {
            geometry: model.geometry(),
            ..NeuralAdaptiveConfig::default()
        };
        c.heading.kp = 200.0;
        c.heading.lambda = 5.0;
        c.heading.gamma = 3000.0;
        c.heading.gamma_eta = 3000.0;
        c.heading.input_gain = model.heading_input_gain();
        c.heading.feedforward = true;
        c.tilt.kp = 6000.0;
        c.tilt.lambda = 10.0;
        c.tilt.gamma = 3500.0;
        c.tilt.gamma_eta = 3500.0;
        c.tilt.input_gain = model.tilt_input_gain();
        c.tilt.feedforward = true;
        c.heading.w0 = 0.1;
        c.tilt.w0 = 0.1;
        c
    }
}

impl Default for NeuralAdaptiveConfig {
    /// Defaults for the loop the gateway runs (500 Hz, one period of bus delay, 5 ms motor lag,
    /// 200 N m saturation): the paper's structure, heading gains and Lambdas, a tilt gain of 1000
    /// (closed-loop tilt pole about -140 rad/s instead of -840), adaptation gains 10x lower than
    /// the paper's.
    fn default() -> Self {
        NeuralAdaptiveConfig {
            geometry: Geometry::default(),
            torque_limit: 200.0,
            heading: AdaptiveChannelConfig {
                kp: 200.0,
                lambda: 5.0,
                gamma: 300.0,
                gamma_eta: 300.0,
                input_gain: 1.0,
                feedforward: false,
                w0: 0.1,
                w_max: 100.0,
                projection_epsilon: 0.1,
                compensator_pole: 0.5,
                compensator_gain: 50.0,
                robust_gain: 1.0,
                robust_width: 0.05,
                q: [1.0, 1.0],
                axes: heading_axes(),
                width_scale: 1.0,
            },
            tilt: AdaptiveChannelConfig {
                kp: 1000.0,
                lambda: 10.0,
                gamma: 350.0,
                gamma_eta: 350.0,
                input_gain: 1.0,
                feedforward: false,
                w0: 0.1,
                w_max: 400.0,
                projection_epsilon: 0.1,
                compensator_pole: 0.5,
                compensator_gain: 200.0,
                robust_gain: 2.0,
                robust_width: 0.05,
                q: [1.0, 1.0],
                axes: tilt_axes(),
                width_scale: 1.0,
            },
            heading_filter_s: 0.5,
            max_heading_error: crate::regulator::DEFAULT_MAX_HEADING_ERROR,
        }
    }
}

/// One adaptive channel's state.
#[derive(Debug, Clone)]
struct AdaptiveChannel {
    cfg: AdaptiveChannelConfig,
    grid: RbfGrid,
    weights: Vec<f64>,
    weight_norm_sq: f64,
    /// P12 / P11.
    p12: f64,
    /// The compensator state's weight in the adaptation's training signal relative to r:
    /// (gamma_eta / gamma) P12 / P11 (exactly `p12` when the two gains are equal).
    p12_train: f64,
    eta: f64,
    last: ChannelSignals,
}

#[derive(Debug, Clone, Copy, Default)]
struct ChannelSignals {
    nn: f64,
    robust: f64,
}

/// The channel's errors and the reference's "r" signals (y_r_dot, y_r_ddot).
#[derive(Debug, Clone, Copy)]
struct Errors {
    r: f64,
    yr_dot: f64,
    yr_ddot: f64,
}

fn errors(y: f64, y_dot: f64, yd: f64, yd_dot: f64, yd_ddot: f64, lambda: f64) -> Errors {
    let e = y - yd;
    let e_dot = y_dot - yd_dot;
    Errors {
        r: e_dot + lambda * e,
        yr_dot: yd_dot - lambda * e,
        yr_ddot: yd_ddot - lambda * e_dot,
    }
}

impl AdaptiveChannel {
    fn new(cfg: AdaptiveChannelConfig, channel: &'static str) -> Result<Self, ConfigError> {
        cfg.validate(channel)?;
        let grid = RbfGrid::new(&cfg.axes, cfg.width_scale)?;
        let a = [-cfg.kp, -cfg.compensator_gain, 1.0, -cfg.compensator_pole];
        let q = [cfg.q[0], 0.0, 0.0, cfg.q[1]];
        let p = solve_lyapunov(&a, &q, 2).ok_or(ConfigError::NotHurwitz { channel })?;
        let weights = vec![cfg.w0; grid.len()];
        let p12 = p[1] / p[0];
        let p12_train = if cfg.gamma > 0.0 {
            p12 * (cfg.gamma_eta / cfg.gamma)
        } else {
            0.0
        };
        let mut ch = AdaptiveChannel {
            p12,
            p12_train,
            grid,
            weight_norm_sq: 0.0,
            weights,
            eta: 0.0,
            last: ChannelSignals::default(),
            cfg,
        };
        ch.reset();
        Ok(ch)
    }

    fn reset(&mut self) {
        self.weights.fill(self.cfg.w0);
        self.weight_norm_sq = self.weights.iter().map(|w| w * w).sum();
        self.eta = 0.0;
        self.last = ChannelSignals::default();
    }

    /// One step: returns u (input units); `ff` is eq. (15)'s feed-forward y_d_ddot - Lambda
    /// e_dot (used when configured), `z` the network input.
    fn step(&mut self, r: f64, ff: f64, z: &[f64], dt: f64) -> f64 {
        let c = &self.cfg;
        // S = prefix (rows) x suffix (columns), never written out: W . S and W + b S are
        // formed row by row from the two factors (27 x 27 for the tilt network's 729 nodes).
        self.grid.evaluate_factors(z);
        let (sp, sq) = (self.grid.prefix(), self.grid.suffix());
        let s_norm_sq = self.grid.basis_norm_sq();
        let nn = outer_dot(&self.weights, sp, sq);
        let rho = r + self.p12 * self.eta;
        let robust = c.robust_gain * rho / (rho.abs() + c.robust_width);
        let mut nu = -c.kp * r - c.compensator_gain * self.eta - nn - robust;
        if c.feedforward {
            nu += ff;
        }
        let u = nu / c.input_gain;

        // Projection operator (Lavretsky & Gibson, arXiv:1112.4232) on y = S (gamma r + gamma_eta
        // (P12/P11) eta) = Gamma S rho_train with the convex f(W) = ((1 + eps) ||W||^2 - w_max^2)
        // / (eps w_max^2): Proj(W, y) = y - f (grad f grad f^T / |grad f|^2) y when f > 0 and
        // y . grad f > 0. Here W . y = Gamma rho_train (W . S) = Gamma rho_train nn, so the
        // update is one pass.
        let g = if c.gamma > 0.0 {
            c.gamma * (r + self.p12_train * self.eta)
        } else {
            c.gamma_eta * self.p12 * self.eta
        };
        let w_dot_y = g * nn;
        let wmax2 = c.w_max * c.w_max;
        let eps = c.projection_epsilon;
        let f = ((1.0 + eps) * self.weight_norm_sq - wmax2) / (eps * wmax2);
        let shrink = if f > 0.0 && w_dot_y > 0.0 && self.weight_norm_sq > 0.0 {
            f.min(1.0) * w_dot_y / self.weight_norm_sq
        } else {
            0.0
        };
        let a = 1.0 - dt * shrink;
        let b = dt * g;
        outer_axpby(&mut self.weights, sp, sq, a, b);
        // ||a W + b S||^2 from what is known (||W||^2, W . S = nn, ||S||^2 from the grid's
        // factors) instead of a pass over the weights: equal to rounding (a few ulps a step; a
        // random walk of them over a run, far below anything the projection or the outputs
        // resolve). Rounding can take it below zero when a W + b S is nearly zero: 0 then; a NaN
        // (a non-finite input) stays NaN, so it shows.
        let n = a * a * self.weight_norm_sq + 2.0 * a * b * nn + b * b * s_norm_sq;
        let mut norm_sq = if n < 0.0 { 0.0 } else { n };
        // The projection keeps the continuous-time flow inside the ball; a finite step can still
        // poke out by O(dt^2): pull it back onto the bound.
        if norm_sq > wmax2 {
            let k = c.w_max / norm_sq.sqrt();
            for w in self.weights.iter_mut() {
                *w *= k;
            }
            norm_sq = wmax2;
        }
        self.weight_norm_sq = norm_sq;

        // Compensator, exact discretisation of eta_dot = -a_c eta + r over dt.
        let decay = (-c.compensator_pole * dt).exp();
        self.eta = decay * self.eta + (1.0 - decay) / c.compensator_pole * r;
        self.last = ChannelSignals { nn, robust };
        u
    }
}

/// `w . s` with four independent accumulators (a single running sum is one long chain of
/// dependent additions; four let the compiler use SIMD lanes, and the rows of
/// [`outer_dot`], independent of each other, overlap their chains).
fn dot(w: &[f64], s: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (wc, sc) = (w.chunks_exact(4), s.chunks_exact(4));
    let tail: f64 = wc
        .remainder()
        .iter()
        .zip(sc.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (wc, sc) in wc.zip(sc) {
        for j in 0..4 {
            acc[j] += wc[j] * sc[j];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `W . (p x q)`: the weights as rows of `q.len()`, `sum_i p_i (W_i . q)`.
fn outer_dot(w: &[f64], p: &[f64], q: &[f64]) -> f64 {
    w.chunks_exact(q.len())
        .zip(p)
        .map(|(row, &pi)| pi * dot(row, q))
        .sum()
}

/// `W = a W + b (p x q)` in place, row by row (`W_i = a W_i + (b p_i) q`, elementwise: the
/// compiler vectorises it).
fn outer_axpby(w: &mut [f64], p: &[f64], q: &[f64], a: f64, b: f64) {
    for (row, &pi) in w.chunks_exact_mut(q.len()).zip(p) {
        let c = b * pi;
        for (x, &qj) in row.iter_mut().zip(q) {
            *x = a * *x + c * qj;
        }
    }
}

/// The neural-adaptive law: the two adaptive channels (networks, compensators, robust terms).
#[derive(Debug, Clone)]
pub struct NeuralAdaptiveLaw {
    heading: AdaptiveChannel,
    tilt: AdaptiveChannel,
}

/// The neural-adaptive implicit controller (see the module docs and `docs/controller.md`):
/// [`NeuralAdaptiveLaw`] in the shared [`Regulator`].
pub type NeuralAdaptive = Regulator<NeuralAdaptiveLaw>;

impl NeuralAdaptive {
    /// Builds the controller (allocates the networks; `step` never allocates).
    pub fn new(cfg: NeuralAdaptiveConfig) -> Result<Self, ConfigError> {
        positive("torque_limit", cfg.torque_limit)?;
        positive("geometry.wheel_radius", cfg.geometry.wheel_radius)?;
        positive("geometry.track_width", cfg.geometry.track_width)?;
        non_negative("heading_filter_s", cfg.heading_filter_s)?;
        positive("max_heading_error", cfg.max_heading_error)?;
        let law = NeuralAdaptiveLaw {
            heading: AdaptiveChannel::new(cfg.heading, "heading")?,
            tilt: AdaptiveChannel::new(cfg.tilt, "tilt")?,
        };
        Ok(Regulator::with_law(
            law,
            cfg.geometry,
            cfg.torque_limit,
            cfg.heading_filter_s,
            cfg.max_heading_error,
        ))
    }

    /// The heading network's weights.
    pub fn heading_weights(&self) -> &[f64] {
        &self.law.heading.weights
    }

    /// The tilt network's weights.
    pub fn tilt_weights(&self) -> &[f64] {
        &self.law.tilt.weights
    }

    /// P12/P11 of the heading and tilt channels' Lyapunov solutions (scaled to P11 = 1).
    pub fn lyapunov_mix(&self) -> (f64, f64) {
        (self.law.heading.p12, self.law.tilt.p12)
    }
}

impl ControlLaw for NeuralAdaptiveLaw {
    const NAME: &'static str = "neural-adaptive";

    fn forces(&mut self, meas: &Measurement, reference: &Reference, dt: f64) -> Forces {
        let h = errors(
            meas.heading,
            meas.heading_rate,
            reference.heading,
            reference.heading_rate,
            reference.heading_accel,
            self.heading.cfg.lambda,
        );
        let t = errors(
            meas.tilt,
            meas.tilt_rate,
            reference.tilt,
            reference.tilt_rate,
            reference.tilt_accel,
            self.tilt.cfg.lambda,
        );
        let z1 = [h.yr_ddot, h.yr_dot, meas.tilt, meas.tilt_rate];
        let z3 = [
            t.yr_ddot,
            t.yr_dot,
            t.r,
            meas.speed,
            meas.tilt,
            meas.tilt_rate,
        ];
        Forces {
            filtered_error_heading: h.r,
            filtered_error_tilt: t.r,
            tau_heading: self.heading.step(h.r, h.yr_ddot, &z1, dt),
            tau_forward: -self.tilt.step(t.r, t.yr_ddot, &z3, dt),
        }
    }

    /// The networks' outputs, weight norms and robust terms of the step just taken.
    fn internals(&self, common: Internals) -> Internals {
        Internals {
            network_output_heading: self.heading.last.nn,
            network_output_tilt: self.tilt.last.nn,
            weight_norm_heading: self.heading.weight_norm_sq.sqrt(),
            weight_norm_tilt: self.tilt.weight_norm_sq.sqrt(),
            robust_heading: self.heading.last.robust,
            robust_tilt: self.tilt.last.robust,
            ..common
        }
    }

    /// Weights back to `w0`, compensators to zero.
    fn reset(&mut self) {
        self.heading.reset();
        self.tilt.reset();
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod kernel_tests {
    use super::{dot, outer_axpby, outer_dot};

    #[test]
    fn row_kernels_match_the_plain_loops_over_the_outer_product() {
        for (na, nb) in [(1usize, 1usize), (1, 3), (3, 1), (9, 9), (27, 27), (4, 7)] {
            let p: Vec<f64> = (0..na).map(|i| (i as f64 * 0.37).sin()).collect();
            let q: Vec<f64> = (0..nb).map(|j| (j as f64 * 0.11).cos()).collect();
            let s: Vec<f64> = p
                .iter()
                .flat_map(|pi| q.iter().map(move |qj| pi * qj))
                .collect();
            let w: Vec<f64> = (0..na * nb)
                .map(|k| (k as f64 * 0.05).cos() - 0.3)
                .collect();
            let plain: f64 = w.iter().zip(&s).map(|(a, b)| a * b).sum();
            let got = outer_dot(&w, &p, &q);
            assert!(
                (got - plain).abs() < 1e-12 * (1.0 + plain.abs()),
                "{na}x{nb}: {got} vs {plain}"
            );
            assert!((dot(&w, &s) - plain).abs() < 1e-12 * (1.0 + plain.abs()));
            let mut w2 = w.clone();
            outer_axpby(&mut w2, &p, &q, 0.9, 0.3);
            for (k, (x, (wk, sk))) in w2.iter().zip(w.iter().zip(&s)).enumerate() {
                let want = 0.9 * wk + 0.3 * sk;
                assert!(
                    (x - want).abs() < 1e-15 * (1.0 + want.abs()),
                    "{na}x{nb} node {k}: {x} vs {want}"
                );
            }
        }
    }
}

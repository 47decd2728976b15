//! Gaussian radial-basis-function networks with centres on an evenly spaced grid.
//!
//! `s_i(Z) = exp(-sum_k ((z_k - chi_ik) / beta_k)^2)` over a tensor grid of centres. Each input is
//! first normalised to [-1, 1] over its axis range; the centres sit at the evenly spaced points of
//! [-1, 1] (`nodes` per axis) and the width `beta_k` is the grid spacing (times a scale). Because a
//! diagonal Gaussian is a product over axes, the basis vector is evaluated as the tensor product of
//! per-axis factors: `sum_k nodes_k` exponentials instead of `prod_k nodes_k`, and two for an axis
//! of three nodes (see [`RbfGrid::evaluate_factors`]); the numbers equal the direct formula's to
//! rounding, which the tests check.

use crate::error::{ConfigError, positive};
use serde::{Deserialize, Serialize};

/// One input axis of a grid: the input range mapped to [-1, 1] and the number of centres on it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridAxis {
    /// Lower end of the input range.
    pub min: f64,
    /// Upper end of the input range.
    pub max: f64,
    /// Number of evenly spaced centres (>= 1; 1 puts a single centre at the middle).
    pub nodes: usize,
}

impl GridAxis {
    /// `nodes` centres evenly spaced on [min, max].
    pub const fn new(min: f64, max: f64, nodes: usize) -> Self {
        GridAxis { min, max, nodes }
    }
}

/// The largest `(1/beta)^2` for which a three-node axis takes its factors from two exponentials:
/// their error grows with the exponent's size (the argument `2 zn (1/beta)^2` is rounded before
/// the exponential), about 16 ulps here against 1-2 ulps for three exponentials; narrower widths
/// (width_scale below 0.25) take three. Both networks use width_scale 1: `(1/beta)^2 = 1`.
const MAX_THREE_NODE_EXPONENT: f64 = 16.0;

/// The most inputs a grid takes (the tilt network has 6).
pub const MAX_AXES: usize = 8;

/// A Gaussian RBF basis on an evenly spaced tensor grid, with its evaluation buffers (so that
/// [`RbfGrid::evaluate`] allocates nothing).
#[derive(Debug, Clone, PartialEq)]
pub struct RbfGrid {
    axes: Vec<GridAxis>,
    /// Normalised centres of every axis, concatenated.
    centres: Vec<f64>,
    /// Per-axis 1/beta (normalised units).
    inv_width: Vec<f64>,
    /// Per-axis `exp(-(1/beta)^2)`, for the three-node factors (see `evaluate_factors`).
    side_gain: Vec<f64>,
    /// Per-axis factors of the last evaluation, concatenated like `centres`.
    factors: Vec<f64>,
    /// The basis vector S(Z) of the last evaluation.
    basis: Vec<f64>,
    /// Axes `[..split]` form the prefix product, `[split..]` the suffix product.
    split: usize,
    /// Product of the prefix axes' factors.
    prefix: Vec<f64>,
    /// Product of the suffix axes' factors.
    suffix: Vec<f64>,
}

/// Tensor product of the per-axis factors of `axes` into `out` (last axis fastest), expanded in
/// place from the back; returns its length. An empty `axes` gives `[1]`.
fn expand(out: &mut [f64], axes: &[GridAxis], factors: &[f64]) -> usize {
    out[0] = 1.0;
    let mut len = 1;
    let mut offset = 0;
    for a in axes {
        let f = &factors[offset..offset + a.nodes];
        if let [f0, f1, f2] = *f {
            // Three nodes (every axis of the paper's networks), unrolled: the general loop's
            // control costs more than its three multiplications.
            for i in (0..len).rev() {
                let b = out[i];
                if let Some(dst) = out.get_mut(3 * i..3 * i + 3) {
                    dst.copy_from_slice(&[b * f0, b * f1, b * f2]);
                }
            }
        } else {
            for i in (0..len).rev() {
                let b = out[i];
                for (s, fj) in out[i * a.nodes..(i + 1) * a.nodes].iter_mut().zip(f) {
                    *s = b * fj;
                }
            }
        }
        len *= a.nodes;
        offset += a.nodes;
    }
    len
}

impl RbfGrid {
    /// A grid over `axes` with widths `width_scale` times the grid spacing.
    pub fn new(axes: &[GridAxis], width_scale: f64) -> Result<Self, ConfigError> {
        positive("width_scale", width_scale)?;
        if axes.is_empty() || axes.len() > MAX_AXES {
            return Err(ConfigError::Invalid {
                name: "axes".into(),
                reason: "a network needs 1..=8 input axes",
                value: axes.len() as f64,
            });
        }
        let mut centres = Vec::new();
        let mut inv_width = Vec::new();
        let mut n = 1usize;
        for (k, a) in axes.iter().enumerate() {
            if !(a.min.is_finite() && a.max.is_finite() && a.max > a.min) {
                return Err(ConfigError::Invalid {
                    name: format!("axes[{k}].max"),
                    reason: "axis range must be finite with max > min",
                    value: a.max,
                });
            }
            if a.nodes == 0 || a.nodes > 64 {
                return Err(ConfigError::Invalid {
                    name: format!("axes[{k}].nodes"),
                    reason: "must be 1..=64",
                    value: a.nodes as f64,
                });
            }
            n = n.saturating_mul(a.nodes);
            let spacing = if a.nodes > 1 {
                2.0 / (a.nodes - 1) as f64
            } else {
                2.0
            };
            inv_width.push(1.0 / (spacing * width_scale));
            for j in 0..a.nodes {
                centres.push(if a.nodes > 1 {
                    -1.0 + spacing * j as f64
                } else {
                    0.0
                });
            }
        }
        if n > 1 << 16 {
            return Err(ConfigError::Invalid {
                name: "axes".into(),
                reason: "at most 65536 nodes",
                value: n as f64,
            });
        }
        let split = axes.len() / 2;
        let na: usize = axes[..split].iter().map(|a| a.nodes).product();
        let nb: usize = axes[split..].iter().map(|a| a.nodes).product();
        Ok(RbfGrid {
            split,
            prefix: vec![0.0; na.max(1)],
            suffix: vec![0.0; nb.max(1)],
            axes: axes.to_vec(),
            factors: vec![0.0; centres.len()],
            centres,
            side_gain: inv_width.iter().map(|iw| (-iw * iw).exp()).collect(),
            inv_width,
            basis: vec![0.0; n],
        })
    }

    /// Number of nodes (the product of the axes' node counts).
    pub fn len(&self) -> usize {
        self.basis.len()
    }

    /// Whether the grid has no nodes (never true for a constructed grid).
    pub fn is_empty(&self) -> bool {
        self.basis.is_empty()
    }

    /// Number of inputs.
    pub fn dims(&self) -> usize {
        self.axes.len()
    }

    /// The axes.
    pub fn axes(&self) -> &[GridAxis] {
        &self.axes
    }

    /// The centre of node `i` in input units (the last axis varies fastest).
    pub fn centre(&self, mut i: usize, out: &mut [f64]) {
        let mut offset = self.centres.len();
        for k in (0..self.axes.len()).rev() {
            let a = &self.axes[k];
            offset -= a.nodes;
            let j = i % a.nodes;
            i /= a.nodes;
            let half = 0.5 * (a.max - a.min);
            out[k] = a.min + half + half * self.centres[offset + j];
        }
    }

    /// The width beta_k of axis k in input units.
    pub fn width(&self, k: usize) -> f64 {
        0.5 * (self.axes[k].max - self.axes[k].min) / self.inv_width[k]
    }

    /// Evaluates S(Z) into the internal buffer and returns it. `z` must have [`RbfGrid::dims`]
    /// entries (extra entries are ignored). No allocation.
    pub fn evaluate(&mut self, z: &[f64]) -> &[f64] {
        self.evaluate_factors(z);
        let nb = self.suffix.len();
        for (row, &p) in self.basis.chunks_exact_mut(nb).zip(&self.prefix) {
            for (s, &q) in row.iter_mut().zip(&self.suffix) {
                *s = p * q;
            }
        }
        &self.basis
    }

    /// Evaluates the two factors of S(Z) without S itself: S is the outer product of
    /// [`RbfGrid::prefix`] (rows) and [`RbfGrid::suffix`] (columns), node `i * suffix.len() + j`
    /// being `prefix[i] * suffix[j]`, so a network can form `W . S` and `W + b S` row by row
    /// without a pass that writes S (see `wipcar_controller::neural`). `z` as for
    /// [`RbfGrid::evaluate`]; [`RbfGrid::basis`] is not updated.
    pub fn evaluate_factors(&mut self, z: &[f64]) {
        let mut offset = 0;
        for (k, a) in self.axes.iter().enumerate() {
            let half = 0.5 * (a.max - a.min);
            // Inputs are saturated to the network's compact set [-1, 1]: outside it the basis
            // would vanish (and with it the adaptation) instead of extrapolating.
            let zn = ((z[k] - (a.min + half)) / half).clamp(-1.0, 1.0);
            let iw = self.inv_width[k];
            let f = &mut self.factors[offset..offset + a.nodes];
            if a.nodes == 3 && iw * iw <= MAX_THREE_NODE_EXPONENT {
                // Centres -1, 0, 1: exp(-((zn -+ 1) iw)^2) = exp(-(zn iw)^2) exp(-iw^2)
                // exp(+-2 zn iw^2), so two exponentials and a division give the three factors
                // (see MAX_THREE_NODE_EXPONENT for their accuracy; with |zn| <= 1 no
                // intermediate leaves f64's normal range).
                let mid = (-(zn * iw) * (zn * iw)).exp();
                let ratio = (2.0 * zn * iw * iw).exp();
                let side = mid * self.side_gain[k];
                f[0] = side / ratio;
                f[1] = mid;
                f[2] = side * ratio;
            } else {
                for (j, fj) in f.iter_mut().enumerate() {
                    let u = (zn - self.centres[offset + j]) * iw;
                    *fj = (-u * u).exp();
                }
            }
            offset += a.nodes;
        }
        // Tensor product (node index: last axis fastest) as the outer product of the product over
        // the first half of the axes and the product over the second half: two small expansions.
        let split = self.split;
        let offset = self.axes[..split].iter().map(|a| a.nodes).sum::<usize>();
        expand(
            &mut self.prefix,
            &self.axes[..split],
            &self.factors[..offset],
        );
        expand(
            &mut self.suffix,
            &self.axes[split..],
            &self.factors[offset..],
        );
    }

    /// The product of the first half of the axes' factors (S's rows), of the last evaluation.
    pub fn prefix(&self) -> &[f64] {
        &self.prefix
    }

    /// The product of the second half of the axes' factors (S's columns), of the last
    /// evaluation.
    pub fn suffix(&self) -> &[f64] {
        &self.suffix
    }

    /// The basis vector of the last [`RbfGrid::evaluate`] (not updated by
    /// [`RbfGrid::evaluate_factors`]).
    pub fn basis(&self) -> &[f64] {
        &self.basis
    }

    /// `||S||^2` of the last evaluation, from its factors: S is the outer product of the prefix
    /// and suffix products, so its squared norm is the product of theirs (a pass over their
    /// 27 + 27 entries, not the 729 nodes). It equals the sum over the nodes to rounding.
    pub fn basis_norm_sq(&self) -> f64 {
        let sq = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>();
        sq(&self.prefix) * sq(&self.suffix)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn separable_evaluation_equals_the_direct_gaussian_formula() {
        let axes = [
            GridAxis::new(-1.0, 1.0, 3),
            GridAxis::new(-0.1, 0.1, 3),
            GridAxis::new(-3.0, 3.0, 2),
            GridAxis::new(-1.0, 1.0, 4),
        ];
        let mut g = RbfGrid::new(&axes, 1.0).unwrap();
        assert_eq!(g.len(), 72);
        let z = [0.3, -0.04, 1.7, -0.9];
        let s = g.evaluate(&z).to_vec();
        let mut c = [0.0; 4];
        for (i, si) in s.iter().enumerate() {
            g.centre(i, &mut c);
            let d: f64 = (0..4).map(|k| ((z[k] - c[k]) / g.width(k)).powi(2)).sum();
            assert!(
                (si - (-d).exp()).abs() < 1e-14,
                "node {i}: {si} vs {}",
                (-d).exp()
            );
        }
        let direct: f64 = s.iter().map(|x| x * x).sum();
        assert!((g.basis_norm_sq() - direct).abs() < 1e-14 * direct);
        // A node's own centre gives it activation 1.
        g.centre(17, &mut c);
        assert!((g.evaluate(&c)[17] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn factors_of_three_node_axes_equal_the_direct_formula_at_every_width_and_input() {
        // width_scale 1 and 0.3: two exponentials per axis; 0.2 ((1/beta)^2 = 25): three.
        for scale in [1.0, 0.3, 0.2] {
            let axes = [GridAxis::new(-1.0, 1.0, 3), GridAxis::new(-3.0, 3.0, 3)];
            let mut g = RbfGrid::new(&axes, scale).unwrap();
            for z in [
                [-1.0, 3.0],
                [1.0, -3.0],
                [-7.0, 40.0],
                [0.37, -1.2],
                [0.0, 0.0],
                [0.999, -2.999],
            ] {
                let s = g.evaluate(&z).to_vec();
                let mut c = [0.0; 2];
                for (i, si) in s.iter().enumerate() {
                    g.centre(i, &mut c);
                    // The network saturates its inputs to the axis range.
                    let d: f64 = (0..2)
                        .map(|k| {
                            ((z[k].clamp(axes[k].min, axes[k].max) - c[k]) / g.width(k)).powi(2)
                        })
                        .sum();
                    let want = (-d).exp();
                    // Rounding an exponent of size d costs about d ulps in either formula.
                    assert!(
                        (si - want).abs() <= 1e-15 * (4.0 + d) * want + 1e-300,
                        "scale {scale} z {z:?} node {i}: {si:e} vs {want:e}"
                    );
                }
                let direct: f64 = s.iter().map(|x| x * x).sum();
                assert!((g.basis_norm_sq() - direct).abs() <= 1e-14 * direct);
            }
        }
    }

    #[test]
    fn centres_are_evenly_spaced_over_the_range() {
        let g = RbfGrid::new(&[GridAxis::new(-3.0, 3.0, 3)], 1.0).unwrap();
        let mut c = [0.0];
        let pts: Vec<f64> = (0..3)
            .map(|i| {
                g.centre(i, &mut c);
                c[0]
            })
            .collect();
        assert_eq!(pts, vec![-3.0, 0.0, 3.0]);
        assert!((g.width(0) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn bad_axes_are_rejected_with_the_axis_named() {
        let e = RbfGrid::new(&[GridAxis::new(1.0, 1.0, 3)], 1.0).unwrap_err();
        assert!(e.to_string().contains("axes[0].max"), "{e}");
        let e = RbfGrid::new(&[GridAxis::new(-1.0, 1.0, 0)], 1.0).unwrap_err();
        assert!(e.to_string().contains("axes[0].nodes"), "{e}");
    }
}

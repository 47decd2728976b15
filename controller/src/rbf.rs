//! Gaussian radial-basis-function networks with centres on an evenly spaced grid.
//!
//! `s_i(Z) = exp(-sum_k ((z_k - chi_ik) / beta_k)^2)` over a tensor grid of centres. Each input is
//! first normalised to [-1, 1] over its axis range; the centres sit at the evenly spaced points of
//! [-1, 1] (`nodes` per axis) and the width `beta_k` is the grid spacing (times a scale). Because a
//! diagonal Gaussian is a product over axes, the basis vector is evaluated as the tensor product of
//! per-axis factors: `sum_k nodes_k` exponentials instead of `prod_k nodes_k` (the numbers are the
//! same as the direct formula, which the tests check).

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
        for i in (0..len).rev() {
            let b = out[i];
            for (s, fj) in out[i * a.nodes..(i + 1) * a.nodes].iter_mut().zip(f) {
                *s = b * fj;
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
        let mut offset = 0;
        for (k, a) in self.axes.iter().enumerate() {
            let half = 0.5 * (a.max - a.min);
            // Inputs are saturated to the network's compact set [-1, 1]: outside it the basis
            // would vanish (and with it the adaptation) instead of extrapolating.
            let zn = ((z[k] - (a.min + half)) / half).clamp(-1.0, 1.0);
            for j in 0..a.nodes {
                let u = (zn - self.centres[offset + j]) * self.inv_width[k];
                self.factors[offset + j] = (-u * u).exp();
            }
            offset += a.nodes;
        }
        // Tensor product (node index: last axis fastest) as the outer product of the product over
        // the first half of the axes and the product over the second half: two small expansions
        // and one dense, vectorisable pass over the nodes.
        let split = self.split;
        let offset = self.axes[..split].iter().map(|a| a.nodes).sum::<usize>();
        let na = expand(
            &mut self.prefix,
            &self.axes[..split],
            &self.factors[..offset],
        );
        let nb = expand(
            &mut self.suffix,
            &self.axes[split..],
            &self.factors[offset..],
        );
        for (row, &p) in self.basis.chunks_exact_mut(nb).zip(&self.prefix[..na]) {
            for (s, &q) in row.iter_mut().zip(&self.suffix[..nb]) {
                *s = p * q;
            }
        }
        &self.basis
    }

    /// The basis vector of the last evaluation.
    pub fn basis(&self) -> &[f64] {
        &self.basis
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
        // A node's own centre gives it activation 1.
        g.centre(17, &mut c);
        assert!((g.evaluate(&c)[17] - 1.0).abs() < 1e-15);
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

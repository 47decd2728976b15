#!/usr/bin/env python3
"""The neural-adaptive controller's step in NumPy, written the way a researcher would: the RBF
networks as a (nodes x inputs) centre matrix and one vectorised Gaussian, the Lyapunov equation
solved once through its Kronecker form, everything else as in controller/src/neural.rs
(default configuration).

  numpy_step.py --bench N        microseconds per step over N steps (CPU time, wall median)
  numpy_step.py --trace N        the same CSV trace as `cargo run --example step_trace -- N`
  numpy_step.py --check FILE     compare with a Rust trace (exit 1 on a mismatch)
"""
import argparse
import itertools
import math
import sys
import time

import numpy as np

DT = 0.002
R_WHEEL, TRACK, TORQUE_LIMIT, HEADING_FILTER_S = 0.5, 0.5, 200.0, 0.5
# The bound on the heading error the law sees, rad (regulator.rs, DEFAULT_MAX_HEADING_ERROR).
MAX_HEADING_ERROR = 0.3
TAU = 2.0 * math.pi

HEADING = dict(kp=200.0, lam=5.0, gamma=300.0, w0=0.1, w_max=100.0, eps=0.1, a_c=0.5, k_c=50.0,
               K=1.0, delta=0.05,
               ranges=[(-1, 1)] * 4, nodes=[2, 4, 2, 2])
TILT = dict(kp=1000.0, lam=10.0, gamma=350.0, w0=0.1, w_max=400.0, eps=0.1, a_c=0.5, k_c=200.0,
            K=2.0, delta=0.05,
            ranges=[(-1, 1), (-0.1, 0.1), (-1, 1), (-3, 3), (-1, 1), (-1, 1)], nodes=[3] * 6)


def lyapunov(A, Q):
    n = A.shape[0]
    K = np.kron(np.eye(n), A.T) + np.kron(A.T, np.eye(n))
    p = np.linalg.solve(K, -Q.flatten(order="F"))
    P = p.reshape((n, n), order="F")
    return 0.5 * (P + P.T)


class Channel:
    def __init__(self, c):
        self.c = c
        axes = [np.linspace(lo, hi, n) for (lo, hi), n in zip(c["ranges"], c["nodes"])]
        self.centres = np.array(list(itertools.product(*axes)))
        self.widths = np.array([(hi - lo) / (n - 1) for (lo, hi), n in zip(c["ranges"], c["nodes"])])
        self.lo = np.array([lo for lo, _ in c["ranges"]], dtype=float)
        self.hi = np.array([hi for _, hi in c["ranges"]], dtype=float)
        A = np.array([[-c["kp"], -c["k_c"]], [1.0, -c["a_c"]]])
        P = lyapunov(A, np.eye(2))
        self.p12 = P[0, 1] / P[0, 0]
        self.W = np.full(len(self.centres), c["w0"])
        self.eta = 0.0

    def step(self, r, z, dt):
        c = self.c
        z = np.clip(np.asarray(z), self.lo, self.hi)
        S = np.exp(-np.sum(((z - self.centres) / self.widths) ** 2, axis=1))
        nn = self.W @ S
        rho = r + self.p12 * self.eta
        robust = c["K"] * rho / (abs(rho) + c["delta"])
        u = -c["kp"] * r - c["k_c"] * self.eta - nn - robust
        # Lavretsky-Gibson projection of y = gamma S rho onto ||W|| <= w_max.
        y = c["gamma"] * rho * S
        n2 = self.W @ self.W
        f = ((1 + c["eps"]) * n2 - c["w_max"] ** 2) / (c["eps"] * c["w_max"] ** 2)
        wy = self.W @ y
        if f > 0 and wy > 0 and n2 > 0:
            y = y - min(f, 1.0) * wy / n2 * self.W
        self.W = self.W + dt * y
        norm = np.linalg.norm(self.W)
        if norm > c["w_max"]:
            self.W *= c["w_max"] / norm
        decay = np.exp(-c["a_c"] * dt)
        self.eta = decay * self.eta + (1 - decay) / c["a_c"] * r
        return u


class NeuralAdaptive:
    def __init__(self):
        self.heading = Channel(HEADING)
        self.tilt = Channel(TILT)
        self.theta_hat = None

    def step(self, meas, ref, dt):
        heading, heading_rate, tilt, tilt_rate, speed = meas
        th_d, th_d_dot, th_d_ddot, al_d, al_d_dot, al_d_ddot = ref
        if self.theta_hat is None:
            self.theta_hat = heading
        else:
            pred = self.theta_hat + heading_rate * dt
            self.theta_hat = pred + dt / (HEADING_FILTER_S + dt) * (heading - pred)
        # The heading error the shortest way round, at most MAX_HEADING_ERROR either way
        # (controller/src/regulator.rs, heading_error_limited): the reference moved to match.
        e = (self.theta_hat - th_d) % TAU
        if e > math.pi:
            e -= TAU
        e = min(max(e, -MAX_HEADING_ERROR), MAX_HEADING_ERROR)
        th_d = self.theta_hat - e
        lam1, lam2 = HEADING["lam"], TILT["lam"]
        e1, e1d = self.theta_hat - th_d, heading_rate - th_d_dot
        e3, e3d = tilt - al_d, tilt_rate - al_d_dot
        r1, r3 = e1d + lam1 * e1, e3d + lam2 * e3
        z1 = [th_d_ddot - lam1 * e1d, th_d_dot - lam1 * e1, tilt, tilt_rate]
        z3 = [al_d_ddot - lam2 * e3d, al_d_dot - lam2 * e3, r3, speed, tilt, tilt_rate]
        tau1 = self.heading.step(r1, z1, dt)
        tau2 = -self.tilt.step(r3, z3, dt)
        left = R_WHEEL * (0.5 * tau2 - tau1 / TRACK)
        right = R_WHEEL * (0.5 * tau2 + tau1 / TRACK)
        return within(left, right, TORQUE_LIMIT)


def within(left, right, limit):
    """Both torques within +-limit, balance first (controller/src/types.rs, WheelTorques::within):
    the common mode kept as close to the request as the box allows, the differential gets what
    is left."""
    def lim(x, lo, hi):
        return min(max(x, lo), hi)
    left = left if math.isfinite(left) else 0.0
    right = right if math.isfinite(right) else 0.0
    common = lim(0.5 * (left + right), 0.5 * (-limit + -limit), 0.5 * (limit + limit))
    d_low = max(common - limit, -limit - common)
    d_high = min(common - -limit, limit - common)
    diff = lim(0.5 * (right - left), d_low, d_high)
    return lim(common - diff, -limit, limit), lim(common + diff, -limit, limit)


def inputs(k):
    t = k * DT
    meas = (-0.2 + 0.25 * t + 0.05 * np.sin(5 * t), 0.25 + 0.25 * np.cos(5 * t),
            0.1 * np.exp(-t) * np.cos(9 * t), -0.9 * np.exp(-t) * np.sin(9 * t),
            0.1 + 0.5 * np.sin(0.7 * t))
    ref = (0.2 * t, 0.2, 0.0, 0.0, 0.0, 0.0)
    return meas, ref


def trace(n):
    c = NeuralAdaptive()
    rows = []
    for k in range(n):
        m, r = inputs(k)
        left, right = c.step(m, r, DT)
        rows.append((k, left, right, np.linalg.norm(c.heading.W), np.linalg.norm(c.tilt.W)))
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bench", type=int)
    ap.add_argument("--trace", type=int)
    ap.add_argument("--check")
    a = ap.parse_args()
    if a.bench:
        c = NeuralAdaptive()
        pre = [inputs(k) for k in range(a.bench)]
        times = []
        cpu0 = time.process_time()
        for m, r in pre:
            t0 = time.perf_counter()
            c.step(m, r, DT)
            times.append(time.perf_counter() - t0)
        cpu = time.process_time() - cpu0
        print(f"numpy_step_us_cpu {cpu / len(pre) * 1e6:.2f}")
        print(f"numpy_step_us_median {np.median(times) * 1e6:.2f}")
    elif a.trace:
        print("k,left,right,weight_norm_heading,weight_norm_tilt")
        for row in trace(a.trace):
            print(",".join([str(row[0])] + [repr(float(x)) for x in row[1:]]))
    elif a.check:
        with open(a.check) as f:
            lines = f.read().split("\n")[1:]
        rust = [list(map(float, l.split(","))) for l in lines if l.strip()]
        mine = trace(len(rust))
        worst = 0.0
        for rr, pr in zip(rust, mine):
            for x, y in zip(rr[1:], pr[1:]):
                worst = max(worst, abs(x - y) / max(1.0, abs(x)))
        print(f"numpy vs rust: {len(rust)} steps, worst relative difference {worst:.3e}")
        # Measured 1.1e-13 (the two sum in different orders; the Rust step forms W . S row by
        # row and tracks ||W||^2 instead of summing it): a bound a few times that.
        if not rust or worst > 1e-12:
            print("MISMATCH between the NumPy and the Rust step", file=sys.stderr)
            sys.exit(1)
    else:
        ap.error("one of --bench, --trace, --check")


if __name__ == "__main__":
    main()

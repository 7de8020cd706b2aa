"""Motion-model throughput: kernels against numpy and against the book's loop written naively.

Prints, in one run, the medians of --repeat runs (after a warm-up that compiles the kernels):
    odometry sampling, 10^6 particles      bayeslog kernel vs numpy reference vs naive loop
    velocity sampling, 10^6 particles      bayeslog kernel vs numpy reference
    odometry density, 10^6 pose pairs      bayeslog kernel vs numpy reference vs naive loop
The naive loop is the book's per-particle pseudocode in plain Python + numpy scalars, timed on
--naive particles and reported as a rate. Target: odometry sampling >= 30 M particles/s.

    python bench/motion.py [--n 1000000] [--repeat 7] [--naive 20000]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from pipeline.motion.fast import log_density_odometry_normal, sample_odometry, sample_velocity
from pipeline.motion.odometry import log_motion_model_odometry, sample_motion_model_odometry
from pipeline.motion.velocity import sample_motion_model_velocity

ALPHA = (0.1, 0.05, 0.2, 0.01)
ALPHA6 = (0.1, 0.01, 0.01, 0.1, 0.01, 0.01)
U = np.array([0.1, 0.5, -0.1])


def rate(fn: Callable[[], object], n: int, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return n / statistics.median(times)


def naive_sample(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Table 5.6 one particle at a time, as the pseudocode reads."""
    out = np.empty_like(x)
    a1, a2, a3, a4 = ALPHA
    r1, t, r2 = U
    for i in range(x.shape[0]):
        rh = r1 - rng.normal(0, math.sqrt(a1 * r1 * r1 + a2 * t * t))
        th = t - rng.normal(0, math.sqrt(a3 * t * t + a4 * (r1 * r1 + r2 * r2)))
        r2h = r2 - rng.normal(0, math.sqrt(a1 * r2 * r2 + a2 * t * t))
        out[i, 0] = x[i, 0] + th * math.cos(x[i, 2] + rh)
        out[i, 1] = x[i, 1] + th * math.sin(x[i, 2] + rh)
        out[i, 2] = x[i, 2] + rh + r2h
    return out


def naive_density(xt: np.ndarray) -> np.ndarray:
    """Table 5.5 one pose pair at a time."""
    a1, a2, a3, a4 = ALPHA
    out = np.empty(xt.shape[0])

    def prob(a: float, b2: float) -> float:
        return math.exp(-0.5 * a * a / b2) / math.sqrt(2 * math.pi * b2)

    for i in range(xt.shape[0]):
        x, y, th = xt[i]
        rh = math.atan2(y, x)
        t = math.hypot(x, y)
        r2h = th - rh
        out[i] = (
            prob(U[0] - rh, a1 * rh * rh + a2 * t * t)
            * prob(U[1] - t, a3 * t * t + a4 * (rh * rh + r2h * r2h))
            * prob(U[2] - r2h, a1 * r2h * r2h + a2 * t * t)
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--naive", type=int, default=20_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    n, rep = args.n, args.repeat
    rng = np.random.default_rng(0)
    x = np.zeros((n, 3))
    xt = np.column_stack([rng.normal(0.5, 0.2, (n, 2)), rng.normal(0, 0.3, n)])
    xs, xts = x[: args.naive], xt[: args.naive]
    rows = {
        "odometry sampling": {
            "bayeslog": rate(lambda: sample_odometry(x, U, ALPHA, rng), n, rep),
            "numpy": rate(lambda: sample_motion_model_odometry(x, U, ALPHA, rng), n, rep),
            "naive loop": rate(lambda: naive_sample(xs, rng), args.naive, 1),
        },
        "velocity sampling": {
            "bayeslog": rate(lambda: sample_velocity(x, [0.5, 0.2], 0.1, ALPHA6, rng), n, rep),
            "numpy": rate(lambda: sample_motion_model_velocity(x, [0.5, 0.2], 0.1, ALPHA6, rng), n, rep),
        },
        "odometry density": {
            "bayeslog": rate(lambda: log_density_odometry_normal(xt, U, np.zeros(3), ALPHA), n, rep),
            "numpy": rate(lambda: log_motion_model_odometry(xt, U, np.zeros(3), ALPHA), n, rep),
            "naive loop": rate(lambda: naive_density(xts), args.naive, 1),
        },
    }
    for name, r in rows.items():
        parts = "  ".join(f"{k} {v / 1e6:8.2f} M/s" for k, v in r.items())
        ratios = "  ".join(f"x{r['bayeslog'] / v:.1f} vs {k}" for k, v in r.items() if k != "bayeslog")
        print(f"{name:18s} {parts}   {ratios}")
    print(
        f"target: odometry sampling >= 30 M particles/s; measured {rows['odometry sampling']['bayeslog'] / 1e6:.1f} (median of {rep})"
    )
    if args.json:
        print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()

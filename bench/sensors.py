"""Ray casting, likelihood field and beam model throughput, printed side by side.

    ray casting     2000 x 2000 map at 5 cm (a drawn building), rays up to 30 m:
                    random free-space rays, and particle-style rays (1,000 poses near each other x 100 beams);
                    the exact traversal measured beside the fast caster
    likelihood field  10,000 poses x 180 beams on a 1000 x 1000 field, with a plain gather of the
                    same number of cells from the same field (the memory limit) as the reference
    beam model      the same 10,000 x 180, ray casting included
Targets (2 cores): >= 6 M random rays/s, >= 20 M particle rays/s, >= 1 G field evaluations/s.

    python bench/sensors.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
from numba import njit, prange

from pipeline.maps.draw import random_building
from pipeline.maps.grid import cell_centres, free_mask
from pipeline.maps.raycast import RayCaster, cast_exact
from pipeline.sensors.beam import beam_log_likelihood_fast
from pipeline.sensors.likelihood_field import LikelihoodField
from pipeline.sensors.params import BeamParams, FieldParams


def median_time(fn: Callable[[], object], repeat: int) -> float:
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


@njit(parallel=True, cache=True, fastmath=True)
def plain_gather(field, n_poses, n_beams, out):
    """The memory limit: as many loads from the same field at scattered cells (a cheap
    multiplicative hash of (pose, beam) as the index: no index array to read, no geometry)."""
    flat = field.reshape(-1)
    mask = 1
    while mask * 2 <= flat.shape[0]:
        mask *= 2
    mask -= 1  # a power-of-two range: the index costs a multiply and a mask, no division
    for i in prange(n_poses):
        s = 0.0
        for k in range(n_beams):
            s += flat[((i * 2654435761) ^ (k * 40503)) & mask]
        out[i] = s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    big = random_building(2000, 0.05, rng)
    rc = RayCaster.build(big)
    free = np.argwhere(free_mask(big))
    n = 200_000
    idx = free[rng.integers(0, len(free), n)]
    xy = cell_centres(big, idx[:, 0], idx[:, 1])
    th = rng.uniform(-np.pi, np.pi, n)
    t_fast = median_time(lambda: rc.cast(xy[:, 0], xy[:, 1], th, max_range=30.0), args.repeat)
    t_exact = median_time(lambda: cast_exact(big, xy[:, 0], xy[:, 1], th, max_range=30.0), args.repeat)
    c = free[rng.integers(len(free))]
    centre = cell_centres(big, c[0], c[1])
    poses = np.column_stack(
        [
            centre[0] + rng.normal(0, 0.3, 1000),
            centre[1] + rng.normal(0, 0.3, 1000),
            rng.uniform(-np.pi, np.pi, 1000),
        ]
    )
    beams = np.linspace(-np.pi, np.pi, 100, endpoint=False)
    t_part = median_time(lambda: rc.cast_scan(poses, beams, max_range=30.0), args.repeat)
    print(
        f"ray casting   random {n / t_fast / 1e6:6.2f} M rays/s (exact traversal {n / t_exact / 1e6:5.2f}, x{t_exact / t_fast:.1f})   target 6"
    )
    print(
        f"ray casting   particle {1e5 / t_part / 1e6:6.2f} M rays/s   target 20   (range_libc: about 2-4 M rays/s, one thread)"
    )

    field_map = random_building(1000, 0.05, np.random.default_rng(1))
    lf = LikelihoodField.build(field_map, FieldParams(), z_max=30.0)
    fp = np.column_stack([rng.uniform(2, 48, (10_000, 2)), rng.uniform(-np.pi, np.pi, 10_000)])
    ranges = rng.uniform(0.5, 10.0, 180)
    angles = np.linspace(-np.pi / 2, np.pi / 2, 180)
    t_field = median_time(lambda: lf.log_likelihood(fp, ranges, angles), args.repeat)
    out = np.empty(10_000)
    t_gather = median_time(lambda: plain_gather(lf.log_p, 10_000, 180, out), args.repeat)
    evals = 10_000 * 180
    print(
        f"likelihood field {evals / t_field / 1e9:5.2f} G evaluations/s ({t_field * 1e3:.1f} ms an update); "
        f"plain gather {evals / t_gather / 1e9:5.2f} G/s: ours is {t_gather / t_field:.0%} of it   target 1 G/s"
    )
    rc_small = RayCaster.build(field_map)
    bp = BeamParams()

    def beam() -> None:
        z_exp = rc_small.cast_scan(fp, angles, max_range=30.0)
        beam_log_likelihood_fast(ranges, z_exp, 30.0, bp)

    t_beam = median_time(beam, args.repeat)
    print(
        f"beam model       {evals / t_beam / 1e6:6.2f} M evaluations/s ({t_beam * 1e3:.0f} ms an update, ray casting included)"
    )


if __name__ == "__main__":
    main()

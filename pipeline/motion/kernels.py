"""numba kernels for the motion models' hot loops: one parallel pass over the particles.

Noise is drawn inside the loop from a counter-based stream: particle i's draws are a hash
(splitmix64) of (key, i), so they do not depend on the number of threads, and the key is
drawn from the caller's ``numpy.random.Generator``: the same generator state gives the same
samples on any machine. Normals come from Marsaglia and Tsang's ziggurat, triangular draws from
the book's sum of two uniforms; both have unit variance and are scaled by each particle's
standard deviation. :func:`standard_draws` returns the very draws the kernels use, so the
tests can check a kernel against the numpy reference formula exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, uint64

TWO_PI = 2.0 * math.pi
NORMAL, TRIANGULAR = 0, 1
_GOLDEN = uint64(0x9E3779B97F4A7C15)
_M1 = uint64(0xBF58476D1CE4E5B9)
_M2 = uint64(0x94D049BB133111EB)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53
_SQRT6_2 = math.sqrt(6.0) / 2.0


@njit(inline="always")
def wrap_scalar(a: float) -> float:
    """One angle wrapped to [-pi, pi) inside a kernel (in range: untouched; else a floor modulo)."""
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % TWO_PI - math.pi


@njit(inline="always")
def _hash(key: np.uint64, counter: np.uint64) -> np.uint64:
    """splitmix64's output function at key + counter * golden: draw number ``counter``."""
    z = key + counter * _GOLDEN
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@njit(inline="always")
def _unit(key: np.uint64, counter: np.uint64) -> float:
    """A uniform draw in (0, 1]."""
    return (float(_hash(key, counter) >> uint64(11)) + 1.0) * _TO_UNIT


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Marsaglia and Tsang's 128-layer ziggurat for the standard normal (J. Stat. Soft. 2000)."""
    m1 = 2147483648.0
    dn = tn = 3.442619855899
    vn = 9.91256303526217e-3
    kn, wn, fn = np.zeros(128, np.int64), np.zeros(128), np.zeros(128)
    q = vn / math.exp(-0.5 * dn * dn)
    kn[0], kn[1] = int((dn / q) * m1), 0
    wn[0], wn[127] = q / m1, dn / m1
    fn[0], fn[127] = 1.0, math.exp(-0.5 * dn * dn)
    for i in range(126, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        kn[i + 1] = int((dn / tn) * m1)
        tn = dn
        fn[i] = math.exp(-0.5 * dn * dn)
        wn[i] = dn / m1
    return kn, wn, fn


ZIG_K, ZIG_W, ZIG_F = _ziggurat_tables()
_ZIG_R = 3.442619855899


@njit(inline="always")
def _bits32(key: np.uint64, counter: np.uint64) -> int:
    """A signed 32-bit draw (as int64) from the same stream as _unit."""
    return int(_hash(key, counter) >> uint64(32)) - 2147483648


@njit(inline="always")
def _normal(
    key: np.uint64, c: np.uint64, kn: np.ndarray, wn: np.ndarray, fn: np.ndarray
) -> tuple[float, np.uint64]:
    """One standard normal by the ziggurat, from counters c, c+1, ...; and the next counter."""
    while True:
        hz = _bits32(key, c)
        c += uint64(1)
        iz = hz & 127
        if abs(hz) < kn[iz]:
            return hz * wn[iz], c  # inside the layer: 98.8 % of draws
        x = hz * wn[iz]
        if iz == 0:  # the base layer's tail beyond r
            while True:
                xt = -math.log(_unit(key, c)) / _ZIG_R
                y = -math.log(_unit(key, c + uint64(1)))
                c += uint64(2)
                if y + y >= xt * xt:
                    return (_ZIG_R + xt) if hz > 0 else -(_ZIG_R + xt), c
        u = _unit(key, c)
        c += uint64(1)
        if fn[iz] + u * (fn[iz - 1] - fn[iz]) < math.exp(-0.5 * x * x):
            return x, c


@njit(inline="always")
def _draws(key: np.uint64, i: int, law: int) -> tuple[float, float, float]:
    """Three unit-variance draws for particle i, from its own counter range."""
    c = uint64(i) << uint64(32)
    if law == NORMAL:
        n0, c = _normal(key, c, ZIG_K, ZIG_W, ZIG_F)
        n1, c = _normal(key, c, ZIG_K, ZIG_W, ZIG_F)
        n2, c = _normal(key, c, ZIG_K, ZIG_W, ZIG_F)
        return n0, n1, n2
    t0 = _unit(key, c) + _unit(key, c + uint64(1)) - 1.0
    t1 = _unit(key, c + uint64(2)) + _unit(key, c + uint64(3)) - 1.0
    t2 = _unit(key, c + uint64(4)) + _unit(key, c + uint64(5)) - 1.0
    # (2u - 1) + (2v - 1) = 2 (u + v - 1): the book's sum of two U(-1, 1), times sqrt(6)/2.
    return 2.0 * _SQRT6_2 * t0, 2.0 * _SQRT6_2 * t1, 2.0 * _SQRT6_2 * t2


@njit(parallel=True, cache=True)
def standard_draws(key: np.uint64, law: int, n: int) -> np.ndarray:
    """(n, 3): the unit-variance draws the kernels use for particles 0..n-1."""
    out = np.empty((n, 3))
    for i in prange(n):
        a, b, c = _draws(key, i, law)
        out[i, 0], out[i, 1], out[i, 2] = a, b, c
    return out


@njit(inline="always")
def _fold(rot: float, backwards: bool) -> float:
    """The rotation the noise scales with: with ``backwards``, one near pi (reverse driving)
    counts as near 0 (nav2's differential model)."""
    if not backwards:
        return rot
    r = abs(rot)
    return min(r, math.pi - r)


@njit(parallel=True, cache=True)
def odometry_sample(
    x: np.ndarray, u: np.ndarray, alpha: np.ndarray, key: np.uint64, law: int, backwards: bool, out: np.ndarray
) -> None:
    """Table 5.6: out[i] = x[i] moved by u[i] (u[0] for all if u has one row), with noise."""
    n = x.shape[0]
    stride = 0 if u.shape[0] == 1 else 1
    a1, a2, a3, a4 = alpha[0], alpha[1], alpha[2], alpha[3]
    for i in prange(n):
        k = i * stride
        rot1, trans, rot2 = u[k, 0], u[k, 1], u[k, 2]
        n1, n2 = _fold(rot1, backwards), _fold(rot2, backwards)
        z0, z1, z2 = _draws(key, i, law)
        t2 = trans * trans
        r1 = rot1 - math.sqrt(a1 * n1 * n1 + a2 * t2) * z0
        tr = trans - math.sqrt(a3 * t2 + a4 * (n1 * n1 + n2 * n2)) * z1
        r2 = rot2 - math.sqrt(a1 * n2 * n2 + a2 * t2) * z2
        h = x[i, 2] + r1
        out[i, 0] = x[i, 0] + tr * math.cos(h)
        out[i, 1] = x[i, 1] + tr * math.sin(h)
        out[i, 2] = wrap_scalar(h + r2)


@njit(parallel=True, cache=True)
def omni_sample(x: np.ndarray, u: np.ndarray, alpha: np.ndarray, key: np.uint64, law: int, out: np.ndarray) -> None:
    """nav2's omni model for every particle (u[0] for all if u has one row): noise along and
    across the reading's bearing rot1 and on the turn rot1 + rot2."""
    n = x.shape[0]
    stride = 0 if u.shape[0] == 1 else 1
    a1, a2, a3, a4, a5 = alpha[0], alpha[1], alpha[2], alpha[3], alpha[4]
    for i in prange(n):
        k = i * stride
        bearing, trans = u[k, 0], u[k, 1]
        rot = wrap_scalar(u[k, 0] + u[k, 2])
        t2, r2 = trans * trans, rot * rot
        z0, z1, z2 = _draws(key, i, law)
        tr = trans + math.sqrt(a3 * t2 + a4 * r2) * z0
        st = math.sqrt(a4 * r2 + a5 * t2) * z1
        b = x[i, 2] + bearing
        c, s = math.cos(b), math.sin(b)
        out[i, 0] = x[i, 0] + tr * c + st * s
        out[i, 1] = x[i, 1] + tr * s - st * c
        out[i, 2] = wrap_scalar(x[i, 2] + rot + math.sqrt(a1 * r2 + a2 * t2) * z2)


@njit(inline="always")
def _sinc(x: float) -> float:
    if abs(x) < 1e-8:
        return 1.0 - x * x / 6.0
    return math.sin(x) / x


@njit(parallel=True, cache=True)
def velocity_sample(
    x: np.ndarray, u: np.ndarray, dt: float, alpha: np.ndarray, key: np.uint64, law: int, out: np.ndarray
) -> None:
    """Table 5.3 for every particle: noisy (v, w, gamma), then an exact arc and the final turn."""
    n = x.shape[0]
    v, w = u[0], u[1]
    v2, w2 = v * v, w * w
    sv = math.sqrt(alpha[0] * v2 + alpha[1] * w2)
    sw = math.sqrt(alpha[2] * v2 + alpha[3] * w2)
    sg = math.sqrt(alpha[4] * v2 + alpha[5] * w2)
    for i in prange(n):
        z0, z1, z2 = _draws(key, i, law)
        vh = v + sv * z0
        wh = w + sw * z1
        g = sg * z2
        half = 0.5 * wh * dt
        chord = vh * dt * _sinc(half)
        mid = x[i, 2] + half
        out[i, 0] = x[i, 0] + chord * math.cos(mid)
        out[i, 1] = x[i, 1] + chord * math.sin(mid)
        out[i, 2] = wrap_scalar(x[i, 2] + 2.0 * half + g * dt)


@njit(parallel=True, cache=True)
def odometry_log_density_normal(
    x_t: np.ndarray,
    u: np.ndarray,
    x_prev: np.ndarray,
    alpha: np.ndarray,
    pure_rotation: float,
    out: np.ndarray,
) -> None:
    """log p(x_t[i] | u, x_prev[i]) of table 5.5 with normal noise, for every pair i."""
    n = x_t.shape[0]
    a1, a2, a3, a4 = alpha[0], alpha[1], alpha[2], alpha[3]
    rot1, trans, rot2 = u[0], u[1], u[2]
    log2pi = math.log(TWO_PI)
    for i in prange(n):
        dx = x_t[i, 0] - x_prev[i, 0]
        dy = x_t[i, 1] - x_prev[i, 1]
        th = math.hypot(dx, dy)
        r1h = 0.0 if th < pure_rotation else wrap_scalar(math.atan2(dy, dx) - x_prev[i, 2])
        r2h = wrap_scalar(x_t[i, 2] - x_prev[i, 2] - r1h)
        t2 = th * th
        v1 = a1 * r1h * r1h + a2 * t2
        vt = a3 * t2 + a4 * (r1h * r1h + r2h * r2h)
        v2 = a1 * r2h * r2h + a2 * t2
        if v1 <= 0.0 or vt <= 0.0 or v2 <= 0.0:
            out[i] = -math.inf  # a point mass, which floating point misses
            continue
        e1 = wrap_scalar(rot1 - r1h)
        et = trans - th
        e2 = wrap_scalar(rot2 - r2h)
        out[i] = -0.5 * (
            e1 * e1 / v1
            + et * et / vt
            + e2 * e2 / v2
            + math.log(v1)
            + math.log(vt)
            + math.log(v2)
            + 3 * log2pi
        )

"""Monte Carlo localization (Probabilistic Robotics, tables 8.2-8.4): a model plus an engine
that is stepped once per scan.

The motion update samples the odometry model (numba kernel), the measurement update weighs
with the likelihood field, weights stay normalised in log space, resampling (any scheme of the
registry) happens when the effective sample size falls below ``resample_ess`` x N. KLD-sampling
chooses N between min and max particles; augmented MCL (alpha_slow, alpha_fast) injects random
particles from free space when the average likelihood drops. A scan far sharper than the motion
noise draws particles from a mixture proposal too (``proposal_ess``, pipeline.filters.proposal).
The places a global start decided against keep small particle sets of their own, and the one
whose scans' evidence overtakes the tracked set's takes over (``hypotheses``,
pipeline.filters.hypotheses).
Like nav2_amcl, the filter updates
only after the robot has moved ``update_min_d`` or turned ``update_min_a`` since the last update.
Parameter names follow nav2_amcl where the concept is the same.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from dataclasses import field as dataclass_field
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtri  # the standard normal quantile; scipy.stats costs a second to import

from pipeline.errors import BadConfigError
from pipeline.filters.driver import Estimate
from pipeline.filters.hypotheses import (
    Hypothesis,
    Lineage,
    apart,
    distinct_modes,
    hypothesis_moments,
    merge_same_places,
    thin,
    thin_rows,
    weigh,
)
from pipeline.filters.moments import heaviest_cluster, weighted_covariance
from pipeline.filters.proposal import (
    balance_log_weights,
    gaussian_log_density,
    laplace_covariance,
    local_mode,
)
from pipeline.filters.resampling import resampler, row_resampler
from pipeline.filters.tempering import tempering_exponent
from pipeline.geometry import beam_endpoints, relative, wrap_angle
from pipeline.maps.grid import cell_centres, free_mask, world_to_cell
from pipeline.motion.fast import sample_odometry, sample_omni
from pipeline.motion.odometry import check_alpha, odometry_controls, sideways_step
from pipeline.motion.residual import motion_residual_ratio
from pipeline.motion.walls import path_blocked, wall_cells
from pipeline.sensors.beam import select_beams
from pipeline.sensors.fit import fit_likelihood_field
from pipeline.sensors.likelihood_field import LikelihoodField, beam_skip_mask
from pipeline.sensors.params import BeamParams, FieldParams
from pipeline.types import GridMap

if TYPE_CHECKING:  # built on first use: the ray caster's module is only needed by the beam model
    from pipeline.maps.raycast import RayCaster, TableStore

F64 = NDArray[np.float64]


# Most candidate cells a beam-model global start scores (a range table of 360 float32
# directions each: 400,000 cells are 580 MB). MIT CSAIL at 5 cm has 326,000.
GLOBAL_BEAM_MAX_CELLS = 400_000
# and no closer than this [m]: the start scores each candidate with a sigma_hit no sharper than
# their spacing, and KLD-sampling, the tracking's first updates and the field do the rest, so a
# finer lattice costs range-table time (9 M rays a 5 cm map like ACES's, 8 of its 10 s of
# setup) for candidates the first updates cannot tell apart.
GLOBAL_BEAM_SPACING = 0.1
# The share of a beam-model global start's particles that are distinct candidates (the rest
# are more draws of them). Where the map and the world differ (a door open, people) the first
# scan ranks the true place low: on robotdata3 from scan 1050 the best 5,000 of 50,000 put no
# particle within 0.96 m of the consensus pose (3-5 within 1 m), and the run ended 6 m along
# the corridor in 3 of 3 seeds; the best 25,000 put one within 0.03-0.08 m (150-180 within
# 1 m), and it ended right in 3 of 3 (bench/localization.py, seeds 0-2).
GLOBAL_BEAM_CANDIDATE_SHARE = 0.5

AUTO_INDEPENDENT_BEAMS = 12.0

#: Lost, whatever the running average: fewer beams than this share fit (a pose 10 m off on the
#: office map still explains 0.35-0.6 of them within 2 sigma; a wrong map about 0.05).
LOST_AGREEMENT = 0.25

#: A drop in agreement is a loss when one of the beam model's RELOCALIZE_CANDIDATES best poses
#: for the scan explains at least this much more of it than the estimate does.
RELOCALIZE_MARGIN = 0.15
RELOCALIZE_CANDIDATES = 20
#: ... and the map contradicts the estimate more than that place: a larger share of the beams
#: passes through a wall (reads CONTRADICTION_SIGMAS sigma_hit past the cast range). A beam that
#: stops short is an object the map lacks (the beam model's z_short); one that goes through a wall
#: is not. Freiburg 079's cluttered room (scans 1120-1250) leaves only 5-40 % of the beams near a
#: wall at the true pose but sends 0-8 % through one, while the room 22 m away that explains more
#: of them sends 0-41 % through; a robot carried 10 m sends 40-50 % through at the tracked pose.
CONTRADICTION_MARGIN = 0.05
CONTRADICTION_SIGMAS = 3.0

#: log p(x | m) of a particle whose motion crossed a wall (the book's 0, kept finite so that a
#: set whose every particle crossed one, a map error, is left as it was).
WALL_LOG_PENALTY = -30.0

#: The online refit of the field (``refit``): every FIT_EVERY updates while tracking, over the
#: endpoints of the last FIT_WINDOW updates at the estimate, once at least FIT_MIN are there.
FIT_EVERY = 10
FIT_WINDOW = 50
FIT_MIN = 500
#: ... and sigma_hit at least a cell (the field's distances are between cell centres: below a cell
#: it is a step function) and at least FIT_MIN_SIGMA [m]: the fit is taken over the estimate's own
#: endpoints, and a field sharper than the map's walls are drawn would take the estimate's error
#: for the map's (a 5 cm floor on MIT CSAIL's 5 cm map gave its tracking a NEES of 2.9-3.1, on
#: the code before the covariance's correction; 0.1 m gives 1.9).
FIT_MIN_SIGMA = 0.1

#: The online scaling of the motion noise (``noise_refit``): over the last NOISE_WINDOW updates
#: while tracking, once NOISE_MIN are there, the NOISE_QUANTILE quantile of the estimate's motion
#: residuals against the odometry (:func:`pipeline.motion.residual.motion_residual_ratio`, in units
#: of the configured alphas' variance), over that quantile of a chi-square with 3 degrees of freedom
#: over 3 (NOISE_Q, what it is when the alphas are right), scales alpha1..alpha5 by NOISE_INFLATE x
#: that, within [NOISE_FLOOR, 1]. A high quantile, not the median, as odometry errors are heavy-
#: tailed (Wean Hall's: the 90th percentile says 0.27-1.1 of nav2's alphas, the median 0.12-0.30)
#: and a set no broader than the typical step loses the slips; the inflation and the floor, as the
#: estimate's motion is pulled toward the odometry by its own prior (a median and a floor of 0.01
#: went 102 -> 96 of 110 forward Wean Hall runs right, the scales falling to 0.01-0.1). Corrected
#: logs, whose odometry is their reference, say 0.03-0.08 (intel-corrected with every length x 3:
#: nav2's alpha2 spread the heading by 1.3 rad a 3 m step).
NOISE_WINDOW = 50
NOISE_MIN = 20
NOISE_QUANTILE = 0.9
NOISE_Q = 2.0838  # scipy.stats.chi2.ppf(0.9, 3) / 3
NOISE_INFLATE = 4.0
NOISE_FLOOR = 0.1

#: The mixture proposal (``proposal_ess``): its default; the predicted belief's covariance
#: floor [m, rad]; the Laplace covariance widened by this factor (in standard deviations), so
#: that the proposal's tails cover the posterior's.
PROPOSAL_ESS = 0.01
PROPOSAL_FLOOR_XY = 0.02
PROPOSAL_FLOOR_THETA = 0.01
PROPOSAL_INFLATE = 1.5
#: The predicted particles a proposal's draw may descend from, for the smoother's genealogy: the
#: ones the proposal covers best (a tree over all of them cost 8-19 ms an update, more than the
#: update).
PROPOSAL_PARENTS = 64

#: Other hypotheses (``hypotheses``): particles each; another place when its centre is this far
#: from the tracked one and from the others [m, rad] (a cluster's diameter and heading width at
#: the default cluster_radius and cluster_angle: nearer is the tracked set's own spread; Wean
#: Hall's doors are 1.5-2 m apart, and at 2 m the true place beside a decided one was never
#: kept); log odds a hypothesis
#: starts with at least (a place that lost the global start's tempered scans by more keeps this
#: chance), below which it never falls, and at which it takes over.
HYPOTHESIS_PARTICLES = 200
HYPOTHESIS_SEPARATION = (1.0, 0.5)
HYPOTHESIS_PRIOR = -20.0
#: The floor is the chance that the scans so far misled rather than the place is wrong: a map
#: older than the log (doors shut on the map and open in the log, furniture moved) can favour
#: a place 6 m along a corridor for a hundred scans (Wean Hall 3 from its scan 850: 500 nats
#: behind, with the sensor's weight, before the later scans put the true place far ahead), and
#: a place dropped then could never come back. Kept at the floor, it takes over as soon as the
#: scans favour it by HYPOTHESIS_SWITCH - HYPOTHESIS_FLOOR.
HYPOTHESIS_FLOOR = -30.0
HYPOTHESIS_SWITCH = 10.0
HYPOTHESIS_START = 4
#: ... and at a global start at most this share of its particles in hypotheses (their weighing is
#: the start's extra cost: at 50,000 particles 25 of them, at 10,000 five).
HYPOTHESIS_SHARE = 0.1


@dataclass(frozen=True)
class MclConfig:
    """The filter's settings (defaults: nav2_amcl's, where the concept is the same)."""

    min_particles: int = 500
    max_particles: int = 5000
    global_particles: int = 50_000  # the first set of a global localization, then KLD down
    alpha: tuple[float, float, float, float] = (0.2, 0.2, 0.05, 0.05)  # motion.alpha1..4's defaults
    # nav2's robot_model_type: "differential" or "omni" (alpha1..4 and alpha5, noise along,
    # across and in turn); the stage resolves "auto" from the log's odometry before the filter runs.
    robot_model: str = "differential"
    alpha5: float = 0.2
    noise: str = "normal"
    # The odometry noise of a rotation near pi is that of one near 0 (nav2's differential model):
    # with the book's, a turn in place whose odometry drifts 5 cm backwards (rot1 = pi) spreads
    # the particles by 2 m at nav2's alphas, and a corridor's doors alias.
    backwards: bool = True
    # A particle whose motion crosses an occupied cell is all but ruled out (motion and maps,
    # section 5.6): in a cluttered room the scans can favour the room next door, and broad
    # motion noise would otherwise carry the estimate through the wall.
    walls: bool = True
    max_beams: int = 60
    # the likelihood field's mixture (sensor.field_*: z_hit, z_rand, sigma_hit, max_dist, nav2's
    # laser_likelihood_max_dist); the beam model's is ``beam``
    field: FieldParams = dataclass_field(default_factory=FieldParams)
    independent_beams: float = 0.0  # what a scan counts as, in independent beams; 0: auto (see beam_weight)
    # While tracking, sigma_hit and z_hit are refitted (maximum likelihood) to the endpoints at
    # the estimate: the configured ones are a broad start that a global localization needs, the
    # map and scanner at hand are often far sharper (MIT CSAIL's: 3-5 cm against 0.2 m).
    refit: bool = True
    # While tracking, alpha1..alpha5 are scaled down to the noise the estimate's own motion shows
    # against the odometry (NOISE_*): never above the configured, which a global localization and a
    # re-localization go back to.
    noise_refit: bool = True
    resample_ess: float = 0.5
    resampler: str = "low_variance"
    pf_err: float = 0.05
    pf_z: float = 0.99
    kld_bin_xy: float = 0.25
    kld_bin_theta: float = math.radians(10)
    recovery_alpha_slow: float = 0.0
    recovery_alpha_fast: float = 0.0
    update_min_d: float = 0.1
    update_min_a: float = 0.1
    free_threshold: float = 0.15  # cells at most this likely occupied count as free space
    global_init: str = "beam"  # or "uniform": start from the poses the beam model likes for the first scan
    measurement: str = "field"  # or "beam": weigh by the beam model (ray casting every particle's beams)
    init_std: tuple[float, float, float] = (0.25, 0.25, 0.26)  # a pose start's std [m, m, rad] (0.26 rad: 15 deg)
    global_headings: int = 72
    # A global start keeps all its particles until one cluster holds this share of the weight
    # within this radius and heading: KLD-sampling would otherwise shrink the set after the
    # first scan and drop the modes a later scan would prefer. (Position alone would take a
    # pose and its half turn for one place: two rooms that mirror each other meet at a door.)
    cluster_radius: float = 0.5
    cluster_angle: float = 0.5
    cluster_weight: float = 0.9
    global_ess: float = 0.5  # until then, scans are tempered so that the ESS stays at least this share
    # Lost: over ``lost_window`` updates the share of beams the estimate explains (endpoint
    # within 2 sigma_hit of a wall) falls below ``lost_ratio`` x its running average. Then,
    # with ``relocalize``, a fresh global start (``global_init``), keeping ``relocalize_keep``
    # of the weight on the particles tracked so far, in case the drop was only clutter.
    lost_window: int = 5
    lost_ratio: float = 0.8
    relocalize: bool = True
    relocalize_keep: float = 0.9
    # nav2_amcl's beam skipping (likelihood field, while tracking): a beam near a wall
    # (beam_skip_distance) for less than beam_skip_threshold of the belief is not scored, unless
    # more than beam_skip_error_threshold of the beams would be skipped. Off as in nav2: on the 16
    # logs of bench/localization.py (3 seeds) it changed no log's figures beyond the seeds' spread.
    do_beamskip: bool = False
    beam_skip_distance: float = 0.5
    beam_skip_threshold: float = 0.3
    beam_skip_error_threshold: float = 0.9
    beam: BeamParams | None = None  # measurement = "beam": its mixture (None: the defaults with sigma_hit)
    # While tracking, a scan that leaves fewer than this share of effective particles is far
    # sharper than the motion noise: as many particles again are drawn around its likelihood's
    # peak near the belief (a mixture proposal, pipeline.filters.proposal); 0: never.
    proposal_ess: float = PROPOSAL_ESS
    # When a global localization is decided, up to this many of the places that lost keep
    # HYPOTHESIS_PARTICLES of their own, and the one whose scans' evidence overtakes the tracked
    # set's takes over (pipeline.filters.hypotheses); 0: the decided place alone.
    hypotheses: int = 8

    def __post_init__(self) -> None:
        if self.min_particles < 1 or self.max_particles < self.min_particles:
            raise BadConfigError(
                f"filter.min_particles = {self.min_particles}, max_particles = {self.max_particles}: "
                "need 1 <= min_particles <= max_particles"
            )
        check_alpha((*self.alpha, self.alpha5), 5)
        if self.robot_model not in ("differential", "omni", "auto"):
            raise BadConfigError(f"motion.robot_model_type = {self.robot_model!r}: expected differential or omni")
        for k in ("pf_err", "kld_bin_xy", "kld_bin_theta"):
            if not getattr(self, k) > 0:
                raise BadConfigError(f"filter.{k} = {getattr(self, k)}: must be > 0")
        if not self.independent_beams >= 0:
            raise BadConfigError(f"sensor.independent_beams = {self.independent_beams}: must be >= 0")
        if not 0 < self.pf_z < 1 or not 0 <= self.resample_ess <= 1:
            raise BadConfigError("filter.pf_z must be in (0, 1) and filter.resample_ess in [0, 1]")
        resampler(self.resampler)
        if self.measurement not in ("field", "beam"):
            raise BadConfigError(f"filter.measurement = {self.measurement!r}: expected field or beam")
        if self.global_init not in ("uniform", "beam"):
            raise BadConfigError(f"filter.global_init = {self.global_init!r}: expected uniform or beam")


def unexplained_bound_z_hit(configured: FieldParams, sigma_hit: float) -> float:
    """The largest z_hit a field of ``sigma_hit`` may have for an unexplained beam to cost no more
    than under ``configured``: the cost's bound log(1 + 2 z_hit max_dist / (sqrt(2 pi) sigma z_rand))
    (:class:`FieldParams`) stays the same while z_hit / z_rand <= (configured ratio) x sigma /
    configured sigma. A refit at the filter's own estimate sees the beams that fit it, so its z_hit
    runs to 1 and its sigma to a cell: at 0.99 and 0.1 m an unexplained beam cost 7.4 nats
    against the configured field's 5.0, and a person in a corridor outweighed a metre of offset."""
    if configured.z_rand <= 0:
        return 1.0
    ratio = configured.z_hit / configured.z_rand * sigma_hit / configured.sigma_hit
    return ratio / (1.0 + ratio)


def nearest_particle(particles: F64, poses: F64, scale: F64) -> NDArray[np.int64]:
    """For each of ``poses``, the index of the nearest of ``particles`` in units of ``scale``
    (x, y, heading; the heading as a point on a circle of radius 1 / its scale, so that -pi
    and pi meet). Brute force: meant for a few dozen particles."""
    out = np.empty(poses.shape[0], dtype=np.int64)
    _nearest_kernel(np.ascontiguousarray(particles, dtype=np.float64), np.ascontiguousarray(poses, dtype=np.float64),
                    np.asarray(scale, dtype=np.float64), out)
    return out


@njit(cache=True)
def _nearest_kernel(particles, poses, scale, out):
    r = 1.0 / scale[2]
    m = particles.shape[0]
    px, py = particles[:, 0] / scale[0], particles[:, 1] / scale[1]
    pc, ps = r * np.cos(particles[:, 2]), r * np.sin(particles[:, 2])
    for i in range(poses.shape[0]):
        best, at = np.inf, 0
        x, y = poses[i, 0] / scale[0], poses[i, 1] / scale[1]
        ci, si = r * math.cos(poses[i, 2]), r * math.sin(poses[i, 2])
        for j in range(m):
            dx, dy, dc, ds = x - px[j], y - py[j], ci - pc[j], si - ps[j]
            d = dx * dx + dy * dy + dc * dc + ds * ds
            if d < best:
                best, at = d, j
        out[i] = at


def logsumexp(a: F64) -> float:
    """log sum exp(a), stable (scipy's is general and several times slower on a vector)."""
    m = float(np.max(a))
    if not math.isfinite(m):
        return m
    return m + math.log(float(np.sum(np.exp(a - m))))


def log_ess(logw: F64) -> float:
    """The effective sample size 1 / sum w^2 of normalised log weights."""
    return float(1.0 / np.exp(logsumexp(2 * logw)))


def beam_weight(used: int, independent_beams: float = 0.0) -> float:
    """The exponent on a scan's likelihood: beams are not independent (neighbours see the same
    wall, an unmapped object or a map error spans many of them), so the product over ``used``
    beams is taken to the power n_eff / used, the scan counting as n_eff independent readings.
    ``independent_beams`` = 0: n_eff = AUTO_INDEPENDENT_BEAMS (at most ``used``)."""
    n_eff = independent_beams if independent_beams > 0 else AUTO_INDEPENDENT_BEAMS
    return min(1.0, n_eff / max(1, used))


def kld_particles(k: ArrayLike, err: float, z_quantile: float) -> F64:
    """Table 8.4's bound: particles needed with k occupied bins (1 for k <= 1), for each k."""
    kk = np.asarray(k, dtype=np.float64)
    km1 = np.maximum(kk - 1, 1.0)
    z = float(ndtri(z_quantile))
    a = 2.0 / (9.0 * km1)
    return np.where(kk > 1, km1 / (2.0 * err) * (1.0 - a + np.sqrt(a) * z) ** 3, 1.0)


@dataclass
class Mcl:
    """The engine: particles and log weights, stepped with odometry poses and scans."""

    grid: GridMap
    cfg: MclConfig
    likelihood_field: LikelihoodField
    angles: F64
    mount: tuple[float, float, float]
    range_min: float
    rng: np.random.Generator
    #: Where a beam-model start's range table is kept across processes (None: this one only).
    tables: TableStore | None = None
    particles: F64 = dataclass_field(default_factory=lambda: np.zeros((0, 3)))
    logw: F64 = dataclass_field(default_factory=lambda: np.zeros(0))
    last_odom: F64 | None = None
    w_slow: float = 0.0
    w_fast: float = 0.0
    #: Particles kept while no cluster dominates (a global start); 0 once one does.
    hold: int = 0
    #: The last update's tempering exponent (1: the scan's whole likelihood).
    beta: float = 1.0
    #: Beam agreement of the last updates, and its running average while tracking.
    recent: list[float] = dataclass_field(default_factory=list)
    typical: float = float("nan")
    _free_xy: F64 | None = None
    _caster: RayCaster | None = None
    _beam_table: tuple[Any, ...] | None = None
    _kld_pending: bool = False  # the pool awaits the next motion update before KLD cuts it
    #: The genealogy (for smoothing): the current particles' indices into the last update's set
    #: (None: no lineage, after a start or a re-localization; -1: a particle injected at random).
    _anc: NDArray[np.int64] | None = None
    #: The last update's particles (their states at that update), normalised log weights after
    #: its measurement, and their ancestors in the update before (see ``_anc``).
    last_update: tuple[F64, F64, NDArray[np.int64] | None] | None = None
    _configured: LikelihoodField | None = None  # the field of the configured mixture (refit)
    _walls: NDArray[np.uint8] | None = None  # occupied cells, for ``walls``
    _endpoints: list[F64] = dataclass_field(default_factory=list)  # endpoint distances of recent updates
    _since_fit: int = 0
    #: The refits so far: (update, sigma_hit, z_hit).
    fits: list[tuple[int, float, float]] = dataclass_field(default_factory=list)
    #: The motion noise's scale on the configured alphas (``noise_refit``), and what it rests on:
    #: the recent updates' residual ratios, the last update's pose, the last motion's control.
    noise_scale: float = 1.0
    _residuals: list[float] = dataclass_field(default_factory=list)
    _moved_from: F64 | None = None
    _last_u: F64 | None = None
    #: The scale at each update (``noise_refit``).
    noise_scales: list[float] = dataclass_field(default_factory=list)
    updates: int = 0
    #: Particles the last update drew from the mixture proposal (0: the motion model's alone).
    proposed: int = 0
    #: The other places (``hypotheses``), each with its log odds against the tracked set.
    others: list[Hypothesis] = dataclass_field(default_factory=list)
    #: The tracked set's place in ``lineage`` (a hypothesis that takes over brings its own), and
    #: every place's poses by update (``Lineage.trace`` of the last one tracked: the trajectory
    #: the log's end decided).
    ident: int = 0
    lineage: Lineage = dataclass_field(default_factory=Lineage)
    #: Seconds spent in each phase, summed over the steps.
    timings: dict[str, float] = dataclass_field(
        default_factory=lambda: {"motion": 0.0, "measurement": 0.0, "resampling": 0.0}
    )
    #: What those phases did, summed over the steps: particle moves (motion) and particle x beam
    #: scores (measurement) of the tracked set (for bench/pipeline_run.py's rates).
    work: dict[str, int] = dataclass_field(default_factory=lambda: {"motion": 0, "measurement": 0})

    @classmethod
    def build(
        cls,
        grid: GridMap,
        cfg: MclConfig,
        *,
        angles: F64,
        range_max: float,
        range_min: float = 0.0,
        mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
        rng: np.random.Generator,
        tables: TableStore | None = None,
    ) -> Mcl:
        lf = LikelihoodField.build(
            grid,
            cfg.field,
            z_max=range_max,
        )
        return cls(grid, cfg, lf, np.asarray(angles, dtype=np.float64), mount, range_min, rng, tables)

    # -- initial beliefs --------------------------------------------------------------
    def free_space(self) -> F64:
        if self._free_xy is None:
            rc = np.argwhere(free_mask(self.grid, self.cfg.free_threshold))
            if rc.shape[0] == 0:
                raise BadConfigError("the map has no free cells to place particles in")
            self._free_xy = cell_centres(self.grid, rc[:, 0], rc[:, 1])
        return self._free_xy

    def random_poses(self, n: int) -> F64:
        xy = self.free_space()
        pick = xy[self.rng.integers(0, xy.shape[0], n)]
        jitter = self.rng.uniform(-0.5, 0.5, (n, 2)) * self.grid.resolution
        return np.column_stack([pick + jitter, self.rng.uniform(-np.pi, np.pi, n)])

    def init_global(self, *, hypotheses: bool = True, models: bool = True) -> None:
        """A uniform global start; ``models`` False keeps the refitted field and motion noise (for a
        look at the set a start would give, not a start)."""
        n = max(self.cfg.global_particles, self.cfg.max_particles)
        self.particles = self.random_poses(n)
        self.logw = np.full(n, -math.log(n))
        self.hold = n
        if models:
            self._configured_models()
        self._anc = None
        self._kld_pending = False
        self.others = []
        if hypotheses:
            self._start_others()

    def init_global_beam(self, ranges: NDArray[np.floating], *, hypotheses: bool = True, models: bool = True) -> None:
        """A global start informed by the first scan: the beam model (which, unlike the
        likelihood field, sees what lies between the laser and the endpoint) scores every free
        cell at ``global_headings`` headings from a precomputed range table, and the particles
        start at the best GLOBAL_BEAM_CANDIDATE_SHARE x ``global_particles`` of those poses,
        jittered within their cell and heading bin, weighted by those scores. The likelihood
        field's updates go on from there, by the configured field and motion noise (``models``
        False: the refitted ones kept, for a look at the set a start would give)."""
        from pipeline.maps.raycast import RangeTable
        from pipeline.sensors.beam import beam_log_likelihood_table, beam_log_table, laser_cell_offset

        c = self.cfg
        if self._beam_table is None:
            free = free_mask(self.grid, c.free_threshold)
            # A large fine map (the TurtleBot's: 1.5 M free cells of 3 cm) would need a range
            # table of many GB: the table then holds every s-th cell (a lattice), the robot's
            # candidate cells are those that put the laser on the lattice, and the jitter below
            # spreads each over its s x s block.
            stride = max(1, math.ceil(math.sqrt(int(free.sum()) / GLOBAL_BEAM_MAX_CELLS)),
                         math.floor(GLOBAL_BEAM_SPACING / self.grid.resolution + 1e-9))
            cast_from = free
            if stride > 1:
                cast_from = np.zeros_like(free)
                cast_from[::stride, ::stride] = free[::stride, ::stride]
            table = RangeTable.shared(self.grid, cast_from, max_range=self.likelihood_field.z_max, store=self.tables)
            # kept: a relocalization scores its scan against the same table
            self._beam_table = (free, stride, np.argwhere(cast_from), table)
        free, stride, lat, table = self._beam_table
        beams = select_beams(self.angles.shape[0], c.max_beams)
        z = np.asarray(ranges, dtype=np.float64)[beams]
        headings = np.linspace(-np.pi, np.pi, c.global_headings, endpoint=False)
        # the configured mixture (a fitted one too), but no sharper than the candidates' spacing:
        # a sigma_hit below it scores how far a candidate lies from the pose, not the scan
        # (measured: sigma 0.05 on a 15 cm lattice left 0.80 of the weight near the truth, 0.95 at 0.2)
        params = self.cfg.beam or BeamParams()
        spacing = stride * self.grid.resolution
        if params.sigma_hit < spacing:
            params = replace(params, sigma_hit=spacing)
        log_table = beam_log_table(z, table.max_range, params)  # the same for every heading
        n = max(c.global_particles, c.max_particles)
        keep = max(1, int(n * GLOBAL_BEAM_CANDIDATE_SHARE))
        # the best `keep` (cell, heading) candidates so far: each heading's scores are merged in
        # and dropped, so memory stays one heading's (the TurtleBot map's 72 headings x 400,000
        # lattice cells held at once came to 0.7 GB)
        best_ll = np.empty(0)
        best_rc = np.empty((0, 2), dtype=np.int64)
        best_k = np.empty(0, dtype=np.int64)
        for j, h in enumerate(headings):
            if stride == 1:
                rc = lat
            else:
                dr, dc = laser_cell_offset(self.grid, float(h), self.mount)
                rc = lat - (dr, dc)
                inside = (rc >= 0).all(axis=1) & (rc[:, 0] < free.shape[0]) & (rc[:, 1] < free.shape[1])
                rc = rc[inside]
                rc = rc[free[rc[:, 0], rc[:, 1]]]
            ll_h = beam_log_likelihood_table(
                table, rc[:, 0], rc[:, 1], float(h), z, self.angles[beams], params, mount=self.mount,
                log_table=log_table,
            )
            top = np.argpartition(ll_h, -keep)[-keep:] if ll_h.size > keep else np.arange(ll_h.size)
            best_ll = np.concatenate([best_ll, ll_h[top]])
            best_rc = np.concatenate([best_rc, rc[top]])
            best_k = np.concatenate([best_k, np.full(top.size, j, dtype=np.int64)])
            if best_ll.size > keep:
                top = np.argpartition(best_ll, -keep)[-keep:]
                best_ll, best_rc, best_k = best_ll[top], best_rc[top], best_k[top]
        # a fixed order (by heading, then cell), whatever order the partitions left
        order = np.lexsort((best_rc[:, 1], best_rc[:, 0], best_k))
        best_ll, best_rc, k = best_ll[order], best_rc[order], best_k[order]
        keep = best_ll.size
        pick = self.rng.integers(0, keep, n)
        # jittered within the cell (and, on a lattice, over the block it stands for), in
        # cell coordinates so that a rotated map's axes are respected
        at = best_rc[pick] + self.rng.uniform(-0.5, 0.5, (n, 2))[:, ::-1]  # (x, y) jitter as (col, row)
        if stride > 1:
            at += self.rng.integers(0, stride, (n, 2)) - stride // 2
        xy = cell_centres(self.grid, at[:, 0], at[:, 1])
        th = headings[k[pick]] + self.rng.uniform(-0.5, 0.5, n) * (2 * np.pi / c.global_headings)
        self.particles = np.column_stack([xy, wrap_angle(th)])
        # The beam model's scores are the prior weights: the first update then weighs the
        # candidates by both models. They are tempered as every scan of a global start is, so
        # that the set keeps ``global_ess`` of its particles: the first scan alone does not
        # decide. robotdata3 from its scan 450 (an open door the map has shut at the true place:
        # its best candidate ranked ~4,000th of 3.3 million, 12 nats below the best) ended 6 m
        # along the corridor in 5 of 10 seeds untempered (seed 0: no particle and no hypothesis
        # left there by scan 9), in 0 of 10 tempered (bench/localization.py).
        lw = best_ll[pick] * beam_weight(int(self.usable(z).sum()), c.independent_beams)
        lw = lw * tempering_exponent(np.full(n, -math.log(n)), lw, c.global_ess)
        self.logw = lw - logsumexp(lw)
        self.hold = n
        if models:
            self._configured_models()
        self._kld_pending = False
        self._anc = None
        self.others = []
        if hypotheses:
            self._start_others()

    def init_pose(self, pose: F64, std: tuple[float, float, float] | None = None) -> None:
        std = std if std is not None else self.cfg.init_std
        n = self.cfg.max_particles
        p = np.asarray(pose, dtype=np.float64) + self.rng.normal(0.0, std, (n, 3))
        p[:, 2] = wrap_angle(p[:, 2])
        self.particles = p
        self.logw = np.full(n, -math.log(n))
        self._kld_pending = False
        self._anc = None
        self.others = []

    # -- the filter ---------------------------------------------------------------------
    def step(self, odom: F64, ranges: NDArray[np.floating]) -> Estimate:
        """One scan with the odometry pose at its time."""
        odom = np.asarray(odom, dtype=np.float64)
        if self.last_odom is None:
            self.last_odom = odom
            self._last_u = None
            return self._update(ranges, resample_allowed=False)
        d = relative(self.last_odom, odom)
        if math.hypot(d[0], d[1]) < self.cfg.update_min_d and abs(d[2]) < self.cfg.update_min_a:
            est = self.estimate(updated=False)
            return est
        u = odometry_controls(self.last_odom, odom)
        self.last_odom = odom
        self._last_u = u
        t0 = time.perf_counter()
        self.particles, self.logw = self._move(self.particles, self.logw, u)
        self.work["motion"] += self.particles.shape[0]
        if self.others:  # one motion update for them all: a call per hypothesis costs more than its particles
            sizes = np.cumsum([h.particles.shape[0] for h in self.others])[:-1]
            moved, moved_w = self._move(np.concatenate([h.particles for h in self.others]),
                                        np.concatenate([h.logw for h in self.others]), u)
            for h, p, lw in zip(self.others, np.split(moved, sizes), np.split(moved_w, sizes), strict=True):
                h.particles, h.logw = p, lw
        if self._kld_pending:
            n = self._kld_count(self.particles)  # a random subset: the pool was shuffled
            self.particles = np.ascontiguousarray(self.particles[:n])
            self.logw = self.logw[:n] - logsumexp(self.logw[:n])
            self._kld_pending = False
            if self._anc is not None:
                self._anc = self._anc[:n]
        self.timings["motion"] += time.perf_counter() - t0
        return self._update(ranges, resample_allowed=True)

    def _move(self, particles: F64, logw: F64, u: F64) -> tuple[F64, F64]:
        """Particles moved by the odometry controls ``u`` (sampled from the motion model), and
        their log weights less the penalty of those whose motion crossed a wall."""
        c = self.cfg
        k = self.noise_scale
        alpha = (c.alpha[0] * k, c.alpha[1] * k, c.alpha[2] * k, c.alpha[3] * k)
        # A differential robot's sideways step is not wheel odometry (a scan matcher's poses, a
        # corrected log): its bearing is no turn the robot made, and only the omni model's noise
        # (along, across, the turn) keeps the heading as sure as the step's own turn allows.
        if c.robot_model == "omni" or (c.robot_model == "differential" and sideways_step(u)):
            moved = sample_omni(particles, u, (*alpha, c.alpha5 * k), self.rng, noise=c.noise)
        elif c.robot_model == "differential":
            moved = sample_odometry(particles, u, alpha, self.rng, noise=c.noise, backwards=c.backwards)
        else:
            raise BadConfigError("motion.robot_model_type = auto: resolve it from the log (choose_robot_model) first")
        if c.walls:
            if self._walls is None:
                self._walls = wall_cells(self.grid)
            blocked = path_blocked(self._walls, self.grid, particles, moved)
            logw = logw + np.where(blocked, WALL_LOG_PENALTY, 0.0)
        return moved, logw

    def _measurement(self, z: F64, angles: F64, poses: F64 | None = None) -> tuple[F64, int]:
        """log p(z | x_i, m) of every particle (or of ``poses``), by the chosen sensor model,
        and how many beams it scored."""
        used = int(self.usable(z).sum())
        own = poses is None
        p = self.particles if poses is None else poses
        if self.cfg.measurement == "field" and self.cfg.do_beamskip and not self.hold and own:
            # Only while tracking: a global start's particles are far apart, and no beam is
            # explained by much of the belief.
            lp, dist = self.likelihood_field.beam_log_likelihoods(
                p, z, angles, mount=self.mount, range_min=self.range_min
            )
            keep = beam_skip_mask(dist <= self.cfg.beam_skip_distance, np.exp(self.logw),
                                  threshold=self.cfg.beam_skip_threshold,
                                  error_threshold=self.cfg.beam_skip_error_threshold)
            return lp[:, keep].sum(axis=1, dtype=np.float64), int(keep.sum())
        if self.cfg.measurement == "field":
            return self.likelihood_field.log_likelihood(p, z, angles, mount=self.mount, range_min=self.range_min), used
        from pipeline.sensors.beam import beam_log_likelihood_fast

        return beam_log_likelihood_fast(z, self._cast(p, angles), self.likelihood_field.z_max, self.beam_params()), used

    def scan_log_likelihood(self, ranges: NDArray[np.floating], poses: F64) -> F64:
        """log p(z | x, m) of one scan at each of ``poses`` by the configured sensor model (a refit
        field's too, not a global start's tempering), its beams weighted as the updates weigh them."""
        beams = select_beams(self.angles.shape[0], self.cfg.max_beams)
        z = np.asarray(ranges, dtype=np.float64)[beams]
        field, self.likelihood_field = self.likelihood_field, self.configured_field
        try:
            ll, used = self._measurement(z, self.angles[beams], poses=np.atleast_2d(poses))
        finally:
            self.likelihood_field = field
        return ll * beam_weight(max(1, used), self.cfg.independent_beams)

    def tracker(self, belief: tuple[F64, F64] | None = None, *, confirm_loss: bool = True,
                rng: np.random.Generator | None = None) -> Mcl:
        """A tracking engine with this one's map, models (the configured sensor model) and current
        belief (or ``belief``: particles and log weights, a hypothesis's), which keeps no hypotheses
        and does not re-localize: for an offline pass over the log (:mod:`pipeline.filters.backward`).
        The map's precomputed tables are shared. ``confirm_loss`` False: a drop in agreement is a
        loss without asking the beam model for a place that explains the scan better (a second
        or so a drop on a large map). ``rng``: its own random stream (None: this one's)."""
        cfg = replace(self.cfg, hypotheses=0, relocalize=False)
        if not confirm_loss:
            cfg = replace(cfg, global_init="uniform")  # _lost's candidates then confirm every drop
        t = self.twin(rng or self.rng, cfg)
        particles, logw = belief if belief is not None else (self.particles, self.logw)
        t.particles, t.logw = particles.copy(), logw.copy()
        return t

    def twin(self, rng: np.random.Generator, cfg: MclConfig | None = None) -> Mcl:
        """A fresh engine (no belief yet) with this one's map, configured sensor model and
        precomputed tables (shared, not rebuilt), its own ``rng`` and ``cfg`` (None: this one's)."""
        t = Mcl(self.grid, cfg or self.cfg, self._configured or self.likelihood_field, self.angles, self.mount,
                self.range_min, rng, self.tables)
        t._free_xy, t._caster, t._beam_table, t._walls = self._free_xy, self._caster, self._beam_table, self._walls
        return t

    def beam_params(self) -> BeamParams:
        """The beam-model updates' mixture: the configured one (None: the defaults with sigma_hit)."""
        return self.cfg.beam or BeamParams(sigma_hit=self.cfg.field.sigma_hit)

    def _cast(self, poses: F64, angles: F64) -> F64:
        """(N, B) ranges the map gives the beams at ``angles`` from ``poses`` (the ray caster is
        built on first use)."""
        from pipeline.maps.raycast import RayCaster

        if self._caster is None:
            self._caster = RayCaster.build(self.grid)
        return self._caster.cast_scan(poses, angles, max_range=self.likelihood_field.z_max, mount=self.mount)

    def _update(self, ranges: NDArray[np.floating], *, resample_allowed: bool) -> Estimate:
        t0 = time.perf_counter()
        beams = select_beams(self.angles.shape[0], self.cfg.max_beams)
        z = np.asarray(ranges, dtype=np.float64)[beams]
        ll, used = self._measurement(z, self.angles[beams])
        self.work["measurement"] += self.particles.shape[0] * z.shape[0]
        used = max(1, used)
        ll = ll * beam_weight(used, self.cfg.independent_beams)
        prior = self.logw
        logw = prior + ll
        total = logsumexp(logw)
        step_ll = float(total)  # log sum w_i p(z | x_i): the scan's likelihood under the belief
        self.beta = 1.0
        self.proposed = 0
        if (
            resample_allowed and not self.hold and self.cfg.proposal_ess > 0 and not self.cfg.do_beamskip
            and log_ess(logw - total) < self.cfg.proposal_ess * self.particles.shape[0]
        ):
            mixed = self._mixture_proposal(prior, ll, z, self.angles[beams], beam_weight(used, self.cfg.independent_beams))
            if mixed is not None:
                logw, ll = mixed
                prior = logw - ll  # the mixed set's weights before the scan (for the recovery averages)
                prior = prior - logsumexp(prior)
                total = logsumexp(logw)
        if self.hold and self.dominant_share(logw - total) >= self.cfg.cluster_weight:
            # With the whole scan, one cluster dominates: the global localization is decided
            # (judged on the scan's full evidence: a tempered set alone could stay below the
            # share for ever when the motion noise spreads it again every step).
            self.hold = 0
            self._keep_others(logw - total)
        if self.hold:
            # A global start's particles are far apart: a sharp likelihood would hand the whole
            # set to whichever few fell nearest a good-looking place. Until one cluster
            # dominates, each scan is tempered (p^beta, beta <= 1) so that the set keeps
            # ``global_ess`` of its particles; the evidence comes in over several scans while
            # the motion noise moves the particles, and no mode is decided by one scan.
            self.beta = tempering_exponent(prior, ll, self.cfg.global_ess)
            logw = prior + self.beta * ll
            total = logsumexp(logw)
        self.logw = logw - total
        self.last_update = (self.particles, self.logw, self._anc)
        self._anc = np.arange(self.particles.shape[0])
        if self.cfg.recovery_alpha_slow > 0:
            # Augmented MCL on the per-beam likelihood under the prior: a scale that does not underflow.
            w_avg = float(np.exp(logsumexp(prior + ll / used)))
            c = self.cfg
            self.w_slow = (
                w_avg if self.w_slow == 0 else self.w_slow + c.recovery_alpha_slow * (w_avg - self.w_slow)
            )
            self.w_fast = (
                w_avg if self.w_fast == 0 else self.w_fast + c.recovery_alpha_fast * (w_avg - self.w_fast)
            )
        ess = log_ess(self.logw)
        t1 = time.perf_counter()
        self.timings["measurement"] += t1 - t0
        resampled = False
        if (
            resample_allowed and ess < self.cfg.resample_ess * self.particles.shape[0]
        ) or self.particles.shape[0] > max(self.cfg.max_particles, self.hold):
            self._resample()
            resampled = True
        self.timings["resampling"] += time.perf_counter() - t1
        est = self.estimate(updated=True, resampled=resampled, log_likelihood=step_ll, ess=ess)
        if self.others and self._weigh_others(z, self.angles[beams], used, step_ll, est.pose):
            est = self.estimate(updated=True, resampled=True, log_likelihood=step_ll)
            est.switched = True
        d, known = self._endpoint_cells(est.pose, z, self.angles[beams])
        est.agreement = self._agreement(d)
        why = None if est.switched else self._lost(est.agreement)
        if why:
            fresh = self._fresh_start(ranges)
            # A drop alone may be clutter or a gap in the map: lost only if some other place
            # (the beam model's best candidates) is contradicted less by the map (fewer beams
            # through its walls; a scan the map does not contradict at the estimate is clutter)
            # and, for a drop, explains this scan clearly better too; for "floor" (hardly a beam
            # fits near the estimate) the contradiction alone decides.
            ang = self.angles[beams]
            best = fresh[0][np.argsort(fresh[1])[-RELOCALIZE_CANDIDATES:]]
            fits = np.array([self.agreement(b, z, ang) for b in best])
            through = self.contradiction(np.vstack([est.pose[None, :], best]), z, ang)
            clearer = through[1:] <= through[0] - CONTRADICTION_MARGIN
            if why == "drop":
                clearer &= fits >= est.agreement + RELOCALIZE_MARGIN
            confirmed = self.cfg.global_init != "beam" or bool(clearer.any())
            est.lost, est.doubted = confirmed, not confirmed
            if confirmed and self.cfg.relocalize:
                self.relocalize(fresh)
                est.relocalized = True
        self._record(est)
        self.updates += 1
        if self.cfg.refit and self.cfg.measurement == "field":
            # what the field calls unexplained: off the map, in unknown cells
            self._refit(est, np.where(known & np.isfinite(d), d, np.inf))
        if self.cfg.noise_refit:
            self._refit_noise(est)
        self.noise_scales.append(self.noise_scale)
        return est

    def _configured_models(self) -> None:
        """A global start's models: the configured field and motion noise, which its breadth needs,
        from its first scan on (not a refit's from the tracking before)."""
        if self._configured is not None and self.likelihood_field is not self._configured:
            self.likelihood_field = self._configured
            self.fits.append((self.updates, self.cfg.field.sigma_hit, self.cfg.field.z_hit))
        self._endpoints.clear()
        self._since_fit = 0
        self._configured_noise()

    def _configured_noise(self) -> None:
        """The configured alphas again, and nothing measured toward their scaling."""
        self._residuals.clear()
        self._moved_from = None
        self.noise_scale = 1.0

    def _refit_noise(self, est: Estimate) -> None:
        """Scale the motion noise to the residuals of the estimate's recent motions against the
        odometry (NOISE_*) while tracking; a global localization, a loss and a re-localization go
        back to the configured alphas, and a switch to another place skips its jump."""
        c = self.cfg
        if self.hold or est.lost or est.relocalized:
            self._configured_noise()
            return
        u, start, self._moved_from = self._last_u, self._moved_from, est.pose.copy()
        if est.switched or start is None or u is None or c.robot_model != "differential" or sideways_step(u):
            return
        self._residuals.append(motion_residual_ratio(u, start, est.pose, c.alpha, backwards=c.backwards))
        del self._residuals[:-NOISE_WINDOW]
        if len(self._residuals) >= NOISE_MIN:
            ratio = float(np.quantile(self._residuals, NOISE_QUANTILE)) / NOISE_Q
            self.noise_scale = min(1.0, max(NOISE_FLOOR, NOISE_INFLATE * ratio))

    def _record(self, est: Estimate) -> None:
        """This update's pose of every place held (``lineage``)."""
        self.lineage.record(self.ident, self.updates, est.pose, est.cov)
        self.lineage.tracked[self.updates] = self.ident
        if self.others:
            for h, mean, cov in zip(self.others, *hypothesis_moments(self.others), strict=True):
                self.lineage.record(h.ident, self.updates, mean, cov)

    def retraced(self) -> dict[int, tuple[F64, F64]]:
        """Update -> (pose, covariance) of the updates at which the place tracked last (its line:
        ``Lineage.trace``) was another hypothesis than the tracked set: where the whole log's
        evidence, not the scans up to that update, puts the robot."""
        return self.lineage.retraced(self.ident)

    def _mixture_proposal(self, prior: F64, ll: F64, z: F64, angles: F64, weight: float) -> tuple[F64, F64] | None:
        """A scan far sharper than the motion noise (the effective sample size below
        ``proposal_ess``): as many particles again, drawn around the mode of the scan's
        likelihood x the predicted belief (:mod:`pipeline.filters.proposal`), join the set,
        both weighed by the balance heuristic. Returns the set's log weights and its particles'
        scan log-likelihoods (the particles and ancestry are extended in place), or None when
        the scan has no peak near the belief."""
        n = self.particles.shape[0]
        w = np.exp(prior - logsumexp(prior))
        mean, cov = weighted_covariance(self.particles, w)
        # a floor: a set of few distinct particles may be flat along some direction
        cov = cov + np.diag([PROPOSAL_FLOOR_XY**2, PROPOSAL_FLOOR_XY**2, PROPOSAL_FLOOR_THETA**2])
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            return None

        def score(poses: F64) -> F64:
            return weight * self._measurement(z, angles, poses)[0] + gaussian_log_density(poses, mean, cov)

        start = self.particles[int(np.argmax(prior + ll))]
        sd = np.sqrt(np.diag(cov))
        mode, _ = local_mode(score, start, sd / 2)
        lap = laplace_covariance(score, mode, np.maximum(sd / 8, [self.grid.resolution / 2] * 2 + [0.005]))
        if lap is None:
            return None
        lap = lap * PROPOSAL_INFLATE**2
        draw = mode + self.rng.standard_normal((n, 3)) @ np.linalg.cholesky(lap).T
        draw[:, 2] = wrap_angle(draw[:, 2])
        ll_new = weight * self._measurement(z, angles, draw)[0]
        poses = np.vstack([self.particles, draw])
        lls = np.concatenate([ll, ll_new])
        log_g = gaussian_log_density(poses, mean, cov)
        log_q = gaussian_log_density(poses, mode, lap)
        logw = balance_log_weights(log_g + lls, log_g, log_q, n_prior=n, n_proposal=n,
                                   prior_log_weights=prior - logsumexp(prior))
        if self._anc is not None:
            # A draw has no parent; for the smoother's genealogy it descends from the predicted
            # particle nearest it (in the belief's standard deviations) of PROPOSAL_PARENTS:
            # without one, a sharp scan's weight all on the draws ended every lineage, and the
            # smoothed poses of the ten updates before (a global start's among them) were NaN.
            cand = np.argpartition(log_q[:n], -PROPOSAL_PARENTS)[-PROPOSAL_PARENTS:] if n > PROPOSAL_PARENTS \
                else np.arange(n)
            self._anc = np.concatenate([self._anc, self._anc[cand[nearest_particle(self.particles[cand], draw, sd)]]])
        self.particles = np.ascontiguousarray(poses)
        self.proposed = n
        return logw, lls

    def _refit(self, est: Estimate, distances: F64) -> None:
        """Refit the field's sigma_hit and z_hit to the recent endpoints' ``distances`` to the
        nearest wall at the estimate while tracking; a global localization (a start, a
        re-localization) goes back to the configured mixture, whose breadth it needs."""
        if self._configured is None:
            self._configured = self.likelihood_field
        if self.hold or est.lost:
            self._endpoints.clear()
            self._since_fit = 0
            if self.likelihood_field is not self._configured:
                self.likelihood_field = self._configured
                self.fits.append((self.updates, self.cfg.field.sigma_hit, self.cfg.field.z_hit))
            return
        self._endpoints.append(distances)
        del self._endpoints[:-FIT_WINDOW]
        self._since_fit += 1
        if self._since_fit < FIT_EVERY or sum(e.shape[0] for e in self._endpoints) < FIT_MIN:
            return
        d = np.concatenate(self._endpoints)
        self._since_fit = 0
        # Below a cell the field is a step function of the quantized distance; beyond a quarter
        # of the cap the fit is taking clutter for walls.
        fit = fit_likelihood_field(d, max_dist=self.cfg.field.max_dist, min_sigma=max(self.grid.resolution, FIT_MIN_SIGMA)).params
        sigma = min(fit.sigma_hit, 0.25 * self.cfg.field.max_dist)
        z_hit = min(max(fit.z_hit, 0.5), unexplained_bound_z_hit(self.cfg.field, sigma))
        if self.fits and self.likelihood_field is not self._configured:
            _, s0, z0 = self.fits[-1]
            if abs(sigma / s0 - 1) < 0.05 and abs(z_hit - z0) < 0.01:
                return  # not worth a new field
        params = FieldParams(z_hit=z_hit, z_rand=1.0 - z_hit, sigma_hit=sigma, max_dist=self.cfg.field.max_dist)
        self.likelihood_field = self._configured.with_params(params)
        self.fits.append((self.updates, sigma, z_hit))

    @property
    def configured_field(self) -> LikelihoodField:
        """The likelihood field of the configured mixture (not a refit's)."""
        return self._configured or self.likelihood_field

    def usable(self, z: F64) -> NDArray[np.bool_]:
        """The readings a sensor model scores: finite, below the maximum range, above the minimum."""
        return np.isfinite(z) & (z < self.likelihood_field.z_max) & (z >= self.range_min)

    def contradiction(self, poses: F64, z: F64, angles: F64) -> F64:
        """Per pose, the share of usable beams that read more than CONTRADICTION_SIGMAS x
        sigma_hit (and a cell) past the range cast on the map: beams through a wall."""
        ok = self.usable(z)
        if not ok.any():
            return np.zeros(poses.shape[0])
        expected = self._cast(poses, angles[ok])
        tol = max(CONTRADICTION_SIGMAS * self.cfg.field.sigma_hit, self.grid.resolution)
        return np.asarray(np.mean(z[ok][None, :] > expected + tol, axis=1), dtype=np.float64)

    def agreement(self, pose: F64, z: F64, angles: F64) -> float:
        """The share of usable beams whose endpoint at ``pose`` lies within 2 sigma_hit of a
        wall (the field's hits; NaN when no beam is usable)."""
        return self._agreement(self._endpoint_cells(pose, z, angles)[0])

    def _agreement(self, d: F64) -> float:
        return float(np.mean(d <= 2 * self.cfg.field.sigma_hit)) if d.size else float("nan")

    def _endpoint_cells(self, pose: F64, z: F64, angles: F64) -> tuple[F64, NDArray[np.bool_]]:
        """For each usable beam's endpoint at ``pose``: the distance [m] from its cell to the
        nearest wall (NaN beyond the field), and whether its cell is known on the map."""
        ok = self.usable(z)
        _, ex, ey = beam_endpoints(pose[None, :], z[None, ok], angles[ok], self.mount)
        r, c = world_to_cell(self.grid, np.stack([ex[0], ey[0]], axis=-1))
        d = self.likelihood_field.cell_distance(r, c)
        h, w = self.grid.occupancy.shape
        inside = (r >= 0) & (c >= 0) & (r < h) & (c < w)
        known = np.zeros(d.shape, dtype=bool)
        known[inside] = np.isfinite(self.grid.occupancy[r[inside], c[inside]])
        return d, known

    def _lost(self, a: float) -> str | None:
        """The reference-free test: the window's mean agreement against the running average
        of the updates that were tracking (a global localization in progress is not lost):
        "floor" (hardly a beam fits), "drop" (well below the running average) or None."""
        if self.hold or not math.isfinite(a):
            self.recent.clear()
            return None
        w = self.cfg.lost_window
        self.recent.append(a)
        del self.recent[:-w]
        if len(self.recent) < w:
            return None
        m = float(np.mean(self.recent))
        if m < LOST_AGREEMENT:  # whatever it was before: hardly a beam fits
            self.recent.clear()
            return "floor"
        if not math.isfinite(self.typical):
            self.typical = m
            return None
        if m < self.cfg.lost_ratio * self.typical:
            self.recent.clear()
            return "drop"
        if m >= 0.9 * self.typical:  # a drop on its way is not the map's usual agreement
            self.typical += 0.05 * (m - self.typical)
        return None

    def _fresh_start(self, ranges: NDArray[np.floating]) -> tuple[F64, F64]:
        """The particles and log weights a global start (``global_init``) at this scan would
        have; the engine's own set is left as it was."""
        kept = self.particles, self.logw, self.hold, self._anc, self.others
        if self.cfg.global_init == "beam":
            self.init_global_beam(ranges, hypotheses=False, models=False)  # those of the set relocalize() makes
        else:
            self.init_global(hypotheses=False, models=False)
        fresh = self.particles, self.logw
        self.particles, self.logw, self.hold, self._anc, self.others = kept
        return fresh

    def _start_others(self) -> None:
        """At a global start: the heaviest HYPOTHESIS_START x ``hypotheses`` distinct places of
        the set (at most HYPOTHESIS_SHARE of its particles' worth) become hypotheses too, their
        log odds against the whole set their share of its weight. The global start's resampling
        may lose a place the first scans disfavour (a corridor's two directions); its hypothesis
        is weighed by the scans all the same."""
        self.others = []
        most = min(HYPOTHESIS_START * self.cfg.hypotheses,
                   int(HYPOTHESIS_SHARE * self.particles.shape[0]) // HYPOTHESIS_PARTICLES)
        self._others_from(self.logw, most=most, skip_heaviest=False, base=0.0)

    def _keep_others(self, logw: F64) -> None:
        """At a decided global start: the hypotheses on the decided place are dropped, the
        heaviest other places of the set (``logw``, its log weights with the whole scan) join
        them, with their log odds against the decided one from their weights (at least
        HYPOTHESIS_PRIOR), and the ``hypotheses`` likeliest are kept."""
        mask = self.dominant_cluster(logw)
        w = np.exp(logw)
        place = weighted_covariance(self.particles[mask], w[mask] / w[mask].sum())[0]
        main = float(np.log(w[mask].sum()))
        # the odds against the whole set become odds against the decided place
        self.others = [h for h in self.others if apart(h.centre(), place, HYPOTHESIS_SEPARATION)]
        for h in self.others:
            h.log_odds -= main
        self._others_from(logw, most=self.cfg.hypotheses, skip_heaviest=True, base=main,
                          away_from=[h.centre() for h in self.others])
        self.others = sorted(self.others, key=lambda h: -h.log_odds)[: self.cfg.hypotheses]

    def _others_from(self, logw: F64, *, most: int, skip_heaviest: bool, base: float,
                     away_from: list[F64] | None = None) -> None:
        """Hypotheses from the set's distinct clusters (``distinct_modes``), each with
        HYPOTHESIS_PARTICLES drawn from its particles and log odds its share less ``base``
        (at least HYPOTHESIS_PRIOR)."""
        c = self.cfg
        if c.hypotheses <= 0 or most <= 0:
            return
        modes = distinct_modes(self.particles, logw, radius=c.cluster_radius, angle=c.cluster_angle,
                               separation=HYPOTHESIS_SEPARATION, most=most, min_log_share=-700.0,
                               skip_heaviest=skip_heaviest, away_from=away_from)
        scheme = resampler(c.resampler)
        for mask, share in modes:
            p, lw = thin(self.particles[mask], logw[mask], HYPOTHESIS_PARTICLES, scheme, self.rng)
            ident = self.lineage.birth(self.ident, self.updates)
            self.others.append(Hypothesis(p, lw, max(HYPOTHESIS_PRIOR, share - base), ident))

    def _weigh_others(self, z: F64, angles: F64, used: int, step_ll: float, pose: F64) -> bool:
        """The scan weighs every other hypothesis: its log odds move by its evidence less the
        tracked set's (``step_ll``), never below HYPOTHESIS_FLOOR; one that falls onto the tracked
        place is dropped; one that reaches HYPOTHESIS_SWITCH takes over, and the tracked set becomes
        a hypothesis. True when one took over."""
        poses = np.stack([h.particles for h in self.others])  # one size: HYPOTHESIS_PARTICLES
        ll, _ = self._measurement(z, angles, poses=poses.reshape(-1, 3))
        ll = ll * beam_weight(used, self.cfg.independent_beams)
        totals, logw, ess = weigh(np.stack([h.logw for h in self.others]), ll.reshape(poses.shape[:2]))
        thinned = np.flatnonzero(ess < self.cfg.resample_ess * poses.shape[1])  # not where NaN: dropped
        if thinned.size:
            poses[thinned], logw[thinned] = thin_rows(poses[thinned], logw[thinned], HYPOTHESIS_PARTICLES,
                                                      row_resampler(self.cfg.resampler), self.rng)
        weighed: list[Hypothesis] = []
        for h, total, p, lw in zip(self.others, totals, poses, logw, strict=True):
            if not math.isfinite(total):
                continue
            h.log_odds = max(HYPOTHESIS_FLOOR, h.log_odds + float(total) - step_ll)
            h.particles, h.logw = p, lw
            weighed.append(h)
        here = None if self.hold else pose
        kept: list[Hypothesis] = []
        centres: list[F64] = []
        for h, centre in zip(weighed, hypothesis_moments(weighed)[0] if weighed else [], strict=True):
            if here is None or apart(centre, here, HYPOTHESIS_SEPARATION):
                kept.append(h)
                centres.append(centre)
        # copies: within one of KLD-sampling's bins of each other, a state the filter does not
        # count twice (places 1 m apart along a corridor are not copies: its doors alias them)
        self.others = kept = merge_same_places(kept, centres, (self.cfg.kld_bin_xy, self.cfg.kld_bin_theta))
        best = max(range(len(kept)), key=lambda k: kept[k].log_odds, default=None)
        # while a global start is undecided, its set holds every place: nothing to take over
        if best is None or self.hold or kept[best].log_odds < HYPOTHESIS_SWITCH:
            return False
        self._take_over(best)
        return True

    def decide_at_end(self) -> float | None:
        """At the end of the log, the likeliest place is the answer: a hypothesis whose log odds
        are above 0 (more likely than the tracked set, short of HYPOTHESIS_SWITCH, the margin an
        online filter waits for before it jumps) takes over. Its log odds then, or None."""
        best = max(range(len(self.others)), key=lambda k: self.others[k].log_odds, default=None)
        if best is None or self.hold or self.others[best].log_odds <= 0:
            return None
        odds = self.others[best].log_odds
        self._take_over(best)
        return odds

    def _take_over(self, best: int) -> None:
        """Hypothesis ``best`` becomes the tracked set, and the tracked set a hypothesis."""
        kept = self.others
        scheme = resampler(self.cfg.resampler)
        win = kept[best]
        n = self.particles.shape[0]
        tracked = thin(self.particles, self.logw, HYPOTHESIS_PARTICLES, scheme, self.rng)
        self.particles, self.logw = thin(win.particles, win.logw, max(n, self.cfg.min_particles), scheme, self.rng)
        lead = win.log_odds  # taken before the loop, which brings the winner's own to 0
        for h in kept:
            h.log_odds -= lead
        kept[best] = Hypothesis(*tracked, -lead, self.ident)
        self.ident = win.ident
        self._anc = None
        self._kld_pending = False
        self._endpoints.clear()
        self.recent.clear()
        self.typical = float("nan")
        self.last_update = (self.particles, self.logw, None)

    def relocalize(self, fresh: tuple[F64, F64]) -> None:
        """Start again from ``fresh`` (a global start's particles and log weights), the tracked
        particles kept with ``relocalize_keep`` of the weight (if the filter was right after
        all, they win the next scans back)."""
        old, old_w = self.particles, self.logw
        self.particles, self.logw = fresh
        self._kld_pending = False
        self._anc = None
        keep = self.cfg.relocalize_keep
        if keep > 0:
            self.particles = np.concatenate([self.particles, old])
            self.logw = np.concatenate([self.logw + math.log(1 - keep), old_w + math.log(keep)])
        self.hold = self.particles.shape[0]
        self._start_others()

    def _resample(self) -> None:
        w = np.exp(self.logw)
        pool = max(self.cfg.max_particles, self.hold)
        idx = resampler(self.cfg.resampler)(w, pool, self.rng)
        # shuffled only when KLD-sampling will keep a prefix of the pool (it must be a random subset)
        subset = not self.hold and self.cfg.min_particles < self.cfg.max_particles
        picked = self.rng.permutation(idx) if subset else idx
        cand = self.particles[picked]
        # KLD-sampling counts the bins the *predicted* particles occupy (table 8.4 samples the
        # motion model before binning): the whole pool is kept, and the next motion update
        # spreads it before the count cuts it down. Counting the resampled copies instead
        # would take a collapsed set's few bins for the belief, and keep too few particles to
        # cover the motion noise of the next step (a sparse log with nav2's default alphas
        # lost track that way).
        n = self.hold if self.hold else pool
        self._kld_pending = not self.hold
        new = cand[:n]
        anc = None if self._anc is None else self._anc[picked[:n]]
        p_random = 0.0
        if self.cfg.recovery_alpha_slow > 0 and self.w_slow > 0:
            p_random = max(0.0, 1.0 - self.w_fast / self.w_slow)
        if p_random > 0:
            k = self.rng.uniform(size=n) < p_random
            if k.any():
                new = new.copy()
                new[k] = self.random_poses(int(k.sum()))
                if anc is not None:
                    anc = np.where(k, -1, anc)
        self._anc = anc
        self.particles = np.ascontiguousarray(new)
        self.logw = np.full(n, -math.log(n))

    def dominant_share(self, logw: F64 | None = None) -> float:
        """The weight within ``cluster_radius`` of the heaviest place (:meth:`dominant_cluster`),
        under the particles' log weights or ``logw`` (normalised)."""
        w = np.exp(self.logw if logw is None else logw)
        return float(w[self.dominant_cluster(logw)].sum())

    def dominant_cluster(self, logw: F64 | None = None) -> NDArray[np.bool_]:
        """The particles within ``cluster_radius`` and ``cluster_angle`` of the heaviest place:
        the particles are binned in cells of those sizes, and the place is the heaviest cell's
        weighted mean."""
        w = np.exp(self.logw if logw is None else logw)
        return heaviest_cluster(self.particles, w, self.cfg.cluster_radius, self.cfg.cluster_angle)

    def _kld_count(self, cand: F64) -> int:
        """The smallest M (between min and max particles) with M >= the KLD bound of the bins
        the first M candidates occupy."""
        c = self.cfg
        if c.min_particles >= min(c.max_particles, cand.shape[0]):
            return min(c.min_particles, cand.shape[0])  # a fixed count: nothing to adapt
        bx = np.floor(cand[:, 0] / c.kld_bin_xy).astype(np.int64)
        by = np.floor(cand[:, 1] / c.kld_bin_xy).astype(np.int64)
        bt = np.floor((cand[:, 2] + np.pi) / c.kld_bin_theta).astype(np.int64)
        key = (bx * 1_000_003 + by) * 1009 + bt
        _, first = np.unique(key, return_index=True)
        new_bin = np.zeros(cand.shape[0], dtype=np.int64)
        new_bin[first] = 1
        k = np.cumsum(new_bin)  # bins occupied by the first m+1 candidates
        bound = kld_particles(k, c.pf_err, c.pf_z)
        m = np.arange(1, cand.shape[0] + 1)
        ok = (m >= bound) & (m >= c.min_particles)
        return int(np.argmax(ok) + 1) if ok.any() else cand.shape[0]

    def estimate(
        self,
        *,
        updated: bool,
        resampled: bool = False,
        log_likelihood: float = float("nan"),
        ess: float | None = None,
    ) -> Estimate:
        w = np.exp(self.logw)
        p = self.particles
        mean, cov = weighted_covariance(p, w)
        if self.hold:
            # Several hypotheses: the pose is the heaviest one's (the mean of them all may lie
            # in a wall between them); the covariance stays that of the whole set.
            near = self.dominant_cluster()
            mean = weighted_covariance(p[near], w[near] / w[near].sum())[0]
        if ess is None:
            ess = float(1.0 / np.sum(w * w))
        return Estimate(mean, cov, int(p.shape[0]), ess, log_likelihood, resampled, updated)

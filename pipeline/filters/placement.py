"""Is the trajectory's place the only one that fits the log? A check over every place of the map.

The passes before this one (the forward filter, its hypotheses, the pass from the end) find
places by sampling, and a place none of their particles came near is never weighed: robotdata3
from its scan 850 settles at one of five places over ten seeds, each confident. This check
takes the whole trajectory as it stands, its scans' endpoints at its poses (a cloud in the frame
of its middle pose), and scores that cloud at every pose of the map at once
(:func:`pipeline.sensors.correlative.correlative_search`): the trajectory moved rigidly, its own
odometry unchanged, so the motion model has no say between the placements and only the scans
decide. Our place scores what the trajectory's scans score; the best placement elsewhere (as far
as two hypotheses must be apart) is a lower bound on what the best other trajectory there would
(its own shape could fit better still). Within HYPOTHESIS_SWITCH of ours, or above, the log does
not decide the place. The stage (``pipeline.stages.filter.settle_place``) tracks the log again
at the placements that come near ours (``PlaceCheck.others``: every one found, best first), and
at ours, before it counts ours as decided.

Measured on the bench's runs at a6bd56d (every Wean Hall run, 3 seeds of every other log): the
runs at a wrong place had margins of -187 to +4 weighted nats, the right ones +32 (a corridor's
two ends) and more.

Pure: an engine's field and models, arrays in, a verdict out."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.filters.mcl import HYPOTHESIS_SEPARATION, HYPOTHESIS_SWITCH, Mcl, beam_weight, select_beams
from pipeline.geometry import beam_endpoints, wrap_angle
from pipeline.maps.grid import free_mask
from pipeline.sensors.correlative import (
    cloud_in_frame,
    correlative_search,
    placements_apart,
    refine_placement,
    score_placements,
)

F64 = NDArray[np.float64]

#: At most this many scan endpoints in the cloud (every k-th update's scan beyond it): the
#: search's cost grows with them, its power hardly (a scan's beams are correlated).
MAX_POINTS = 20000


@dataclass(frozen=True)
class PlaceCheck:
    """Our placement's score and the best one elsewhere (weighted nats, as the updates weigh
    scans), where that one is, and how many endpoints the cloud held."""

    score: float
    elsewhere: float | None
    pose: F64 | None  # the trajectory's middle pose, moved to the best placement elsewhere
    distance_m: float | None
    heading: float | None  # how far its heading turned [rad]
    points: int
    frame: F64 | None = None  # the trajectory's middle pose, the cloud's frame
    frame_row: int = -1  # its row
    #: every placement elsewhere found (the middle pose moved there, its score), best first
    others: tuple[tuple[F64, float], ...] = ()

    @property
    def margin(self) -> float | None:
        """Ours less the best elsewhere (None: no other placement)."""
        return None if self.elsewhere is None else self.score - self.elsewhere

    @property
    def decided(self) -> bool:
        """No other place fits the log within HYPOTHESIS_SWITCH of ours."""
        return self.margin is None or self.margin >= HYPOTHESIS_SWITCH

    def as_dict(self) -> dict[str, Any]:
        """For meta.json."""
        alt = None
        if self.pose is not None:
            alt = {"x": float(self.pose[0]), "y": float(self.pose[1]), "theta": float(self.pose[2]),
                   "score": self.elsewhere, "distance_m": self.distance_m,
                   "heading_deg": math.degrees(self.heading or 0.0)}
        return {"score": self.score, "elsewhere": alt, "margin": self.margin, "decided": self.decided,
                "points": self.points}


def scan_endpoints(mcl: Mcl, pose: F64, ranges: NDArray[np.floating]) -> F64:
    """The world endpoints (K, 2) of the beams the sensor model scores, at ``pose``."""
    beams = select_beams(mcl.angles.shape[0], mcl.cfg.max_beams)
    z = np.asarray(ranges, dtype=np.float64)[beams]
    ok = mcl.usable(z)
    _, ex, ey = beam_endpoints(np.asarray(pose, dtype=np.float64)[None], z[None, ok], mcl.angles[beams][ok], mcl.mount)
    return np.column_stack([ex[0], ey[0]])


def check_place(mcl: Mcl, poses: F64, ranges: NDArray[np.floating], scans: NDArray[np.integer],
                rows: NDArray[np.integer]) -> PlaceCheck:
    """The trajectory ``poses`` (one a row) scored at its place and at the best other, over the
    updated ``rows`` (``ranges[scans[r]]`` their scans) on ``mcl``'s configured field."""
    rows = np.asarray(rows)
    field = mcl.configured_field
    n_beams = select_beams(mcl.angles.shape[0], mcl.cfg.max_beams).shape[0]
    every = max(1, math.ceil(rows.shape[0] * n_beams / MAX_POINTS))
    used = rows[::every]
    ends = [scan_endpoints(mcl, poses[r], ranges[scans[r]]) for r in used]
    if not used.size or not sum(e.shape[0] for e in ends):
        return PlaceCheck(0.0, None, None, None, None, 0)
    # the weight a scan's beams get in an update, and the rows the thinning stands for
    weights = np.concatenate([np.full(e.shape[0], beam_weight(max(1, e.shape[0]), mcl.cfg.independent_beams)) for e in ends])
    scale = float(weights.mean()) * rows.shape[0] / used.shape[0]
    middle = int(used[used.shape[0] // 2])
    pivot = poses[middle]
    cloud = cloud_in_frame(ends, pivot)
    here = refine_placement(field, cloud, pivot, span=(0.2, math.radians(1.0)))
    found = correlative_search(field, cloud, free_mask(mcl.grid, mcl.cfg.free_threshold),
                               separation=HYPOTHESIS_SEPARATION)
    apart = [p for p in found if placements_apart(p.pose, pivot, HYPOTHESIS_SEPARATION)]
    if not apart:
        return PlaceCheck(here.score * scale, None, None, None, None, int(cloud.shape[0]), pivot, middle)
    best = apart[0]
    return PlaceCheck(here.score * scale, best.score * scale, best.pose,
                      float(math.hypot(*(best.pose[:2] - pivot[:2]))),
                      abs(float(wrap_angle(best.pose[2] - pivot[2]))), int(cloud.shape[0]), pivot, middle,
                      tuple((p.pose, p.score * scale) for p in apart))


def place_evidence(field_gain: float, beam_gain: float, field_spread: float, beam_spread: float) -> float:
    """How much better a place tracked again explains the log than ours, by the likelihood field
    and the beam model together, each gain in units of its own noise: the most two tracks of one
    place differ by that model (``*_spread``: the tracker's noise in the comparison), and no less
    than HYPOTHESIS_SWITCH. Beyond +1 the place beats ours; below -1 ours beats it.

    The field scores an endpoint by its nearest wall whatever the beam crossed on its way, so a
    place whose beams reach a cluttered room through the corridor's wall fits it as well as the
    place whose beams go through an open door: robotdata3 from its scan 650 (bench/localization.py,
    2026-12-25, seeds 0-9) was moved 10.7-11.3 m along its corridor in 4 of 10 runs by field gains
    of +14 to +22, the wrong place each time, where the beam model, which casts each beam and
    scores its range, put that place 748-873 behind ours (its two tracks of a place 8-180 apart).
    The beam model alone is no judge either: it put the right places of robotdata3 from 850's
    moves 107-204 behind (map older than the log) where the field put them 131-183 ahead, and
    without the place check that log is right in 2 of 10 runs. Measured in each model's noise,
    the model sure of its answer outweighs the one that hardly prefers either."""
    return (field_gain / max(HYPOTHESIS_SWITCH, field_spread)
            + beam_gain / max(HYPOTHESIS_SWITCH, beam_spread))


#: A stretch of the trajectory checked on its own holds this many updates (windows overlap by half).
STRETCH_UPDATES = 40
#: ... and is moved rigidly within this of where it is [m] (headings within STRETCH_TURN [rad]).
STRETCH_SPAN_M = 3.0
STRETCH_TURN = math.radians(6.0)
#: Coarse steps of that search, on a thinned cloud (the best STRETCH_REFINED are refined on the whole).
STRETCH_STEP_M = 0.2
STRETCH_STEP_RAD = math.radians(2.0)
STRETCH_REFINED = 3
#: At most this many endpoints in a stretch's cloud (every k-th update's scan beyond it), and in its
#: thinned cloud (every k-th point).
STRETCH_POINTS = 1500
STRETCH_SEARCH_POINTS = 500


@dataclass(frozen=True)
class StretchAlternative:
    """A stretch of the trajectory (updated rows ``first``..``last``) moved rigidly to a place
    at least a hypothesis's separation from where it is, that fits its scans better by ``gain``
    (weighted nats); ``pose``: its middle row's (``row``) pose moved there."""

    first: int
    last: int
    row: int
    pose: F64
    gain: float


def stretch_alternatives(mcl: Mcl, poses: F64, ranges: NDArray[np.floating], scans: NDArray[np.integer],
                         rows: NDArray[np.integer], *, min_gain: float = HYPOTHESIS_SWITCH) -> list[StretchAlternative]:
    """Each stretch of STRETCH_UPDATES of the updated ``rows`` of the trajectory ``poses`` scored
    where it is and moved rigidly within STRETCH_SPAN_M and STRETCH_TURN (but at least
    HYPOTHESIS_SEPARATION away): the moves that fit the stretch's scans better by more than
    ``min_gain``, best first.

    The check over the whole map (:func:`check_place`) moves the whole trajectory; a filter can
    also be right for most of a log and slip to a neighbouring place in one stretch (a corridor's
    doors are alike, and its length is the odometry's word against sparse scans). Such a slip is
    local: near where it is, along the stretch only."""
    rows = np.asarray(rows)
    field = mcl.configured_field
    n_beams = select_beams(mcl.angles.shape[0], mcl.cfg.max_beams).shape[0]
    g = np.arange(-STRETCH_SPAN_M, STRETCH_SPAN_M + 1e-9, STRETCH_STEP_M)
    h = np.arange(-STRETCH_TURN, STRETCH_TURN + 1e-9, STRETCH_STEP_RAD)
    gx, gy, gh = (a.ravel() for a in np.meshgrid(g, g, h, indexing="ij"))
    apart = np.hypot(gx, gy) > HYPOTHESIS_SEPARATION[0]
    half = STRETCH_UPDATES // 2
    out: list[StretchAlternative] = []
    for k in range(0, max(1, rows.shape[0] - half), half):
        window = rows[k:k + STRETCH_UPDATES]
        if window.shape[0] < half:
            break
        every = max(1, math.ceil(window.shape[0] * n_beams / STRETCH_POINTS))
        used = window[::every]
        ends = [scan_endpoints(mcl, poses[r], ranges[scans[r]]) for r in used]
        if not sum(e.shape[0] for e in ends):
            continue
        scale = float(np.mean([beam_weight(max(1, e.shape[0]), mcl.cfg.independent_beams) for e in ends]))
        scale *= window.shape[0] / used.shape[0]
        middle = int(window[window.shape[0] // 2])
        pivot = poses[middle]
        cloud = cloud_in_frame(ends, pivot)
        here = refine_placement(field, cloud, pivot, span=(0.2, math.radians(1.0)))
        cand = np.column_stack([pivot[0] + gx[apart], pivot[1] + gy[apart], pivot[2] + gh[apart]])
        coarse = score_placements(field, cloud[::max(1, math.ceil(cloud.shape[0] / STRETCH_SEARCH_POINTS))], cand)
        there = max((refine_placement(field, cloud, cand[k], span=(STRETCH_STEP_M, STRETCH_STEP_RAD / 2))
                     for k in np.argsort(coarse)[-STRETCH_REFINED:]), key=lambda p: p.score)
        gain = (there.score - here.score) * scale
        if gain > min_gain and placements_apart(there.pose, pivot, HYPOTHESIS_SEPARATION):
            out.append(StretchAlternative(int(window[0]), int(window[-1]), middle, there.pose, gain))
    return sorted(out, key=lambda a: -a.gain)

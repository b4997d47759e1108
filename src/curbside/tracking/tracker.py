"""Multi-object box tracker: batched filters, gated Hungarian assignment, birth, confirmation,
coasting and deletion (seed paper 003, section IV: Munkres assignment on a t x d cost matrix).

All live tracks are held in arrays (state, covariance, counters) and advanced together by one of
the filters in :mod:`curbside.tracking.filters`. Per frame:

1. predict every track to the frame time;
2. cost matrix tracks x detections, bird's-eye centre distance (or 1 - BEV IoU), infinite across
   classes and beyond the class's gate (which widens with ``gate_growth`` while a track coasts;
   with ``hold_gate``, or ``hold_gate_pedestrian`` for pedestrians, a detection near where a coasting
   track was last seen also counts: the object may have stopped while unseen); Hungarian assignment (scipy) on it; with ``high_score``,
   the detections scoring less are matched only to the tracks the others left (ByteTrack's
   two-stage association);
3. update the matched tracks; unmatched tracks coast (their prediction stands) and are deleted
   after ``max_age`` frames without a detection (tentative ones after ``max_age_tentative``);
4. unmatched detections scoring at least ``birth_score`` and ``high_score`` start tentative
   tracks, confirmed after ``min_hits`` detections, or once ``confirm_hits`` of them score
   ``confirm_score`` or more (with 1: at once where the first does; both scores may be set apart for
   pedestrians, whose false boxes score higher with a learned detector); only
   confirmed tracks are reported, and with ``backfill`` a track's tentative frames are reported
   once it is confirmed (offline use), plus up to ``output_coast`` predicted frames after its
   last detection; with ``stitch_gap``, a track lost and found again later keeps its id
   (:mod:`curbside.tracking.stitch`; its gate may grow at its own ``stitch_growth``, pedestrians' at
   ``stitch_growth_pedestrian``, and with ``stitch_size`` the two tracks' sizes must agree). Offline, a
   track's gaps of up to ``max_gap_fill`` frames are interpolated, longer ones too with
   ``straight_gap`` where the speeds around the gap say the object went straight on.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import params as _params
from ..errors import DataError, ParameterError
from .filters import FilterParams, make_filter

PEDESTRIAN_CLASSES = ("Pedestrian", "Person_sitting", "Person")
_FAR = 1e9
_SIZE = np.arange(4, 7)  # length, width, height in every filter's state


@dataclass(frozen=True)
class TrackerParams:
    """Track management and assignment (seed paper 003's UKF tracker with Hungarian matching).

    The defaults are the values tuned on KITTI tracking sequences 0000-0003 under the issue's
    noise protocol (``curbside evaluate tracking --kitti``: noise seed 0, all four sequences)."""

    filter: str = field(default="ukf", metadata={"help": "motion filter: ukf (13-D, paper), ekf (13-D) or kf (10-D constant velocity, AB3DMOT)"})
    cost: str = field(default="distance", metadata={"help": "assignment cost: distance (bird's-eye centre distance) or iou (1 - BEV IoU)"})
    gate_car: float = field(default=3.0, metadata={"help": "largest centre distance for a match, vehicles and other classes, m", "range": (0, 50.0)})
    gate_pedestrian: float = field(default=1.5, metadata={"help": "largest centre distance for a match, pedestrians, m", "range": (0, 50.0)})
    gate_growth: float = field(default=0.0, metadata={"help": "the distance gate widens by this much per second a track has coasted (its "
                                                                 "predicted position grows uncertain), m/s", "range": (0.0, 50.0), "strict_lower": False})
    hold_gate: float = field(default=0.0, metadata={"help": "a detection within this distance of where a coasting track was last seen "
                                                           "may also match it (the object stood still while unseen, whatever velocity "
                                                           "the filter extrapolates), m; 0: off", "range": (0.0, 50.0), "strict_lower": False})
    hold_gate_pedestrian: float = field(default=-1.0, metadata={"help": "hold_gate for pedestrians (who stop and wait more often "
                                                                       "than cars); -1: hold_gate", "range": (-1.0, 50.0),
                                                                       "strict_lower": False})
    stitch_gap: int = field(default=0, metadata={"help": "offline: a confirmed track starting at most this many frames after another "
                                                         "of its class ended, where that one would be, takes its id (and the gap is "
                                                         "interpolated like any other); 0: off", "range": (0, 10000), "strict_lower": False})
    stitch_growth: float = field(default=-1.0, metadata={"help": "with stitch_gap: the stitching gate widens by this much per "
                                                                 "second of the gap (how far an unseen object may have walked "
                                                                 "off its course), m/s; -1: gate_growth", "range": (-1.0, 50.0),
                                                                 "strict_lower": False})
    stitch_growth_pedestrian: float = field(default=-1.0, metadata={"help": "stitch_growth for pedestrians (a walker may turn "
                                                                           "off its course while unseen, a car seldom); -1: "
                                                                           "stitch_growth", "range": (-1.0, 50.0),
                                                                           "strict_lower": False})
    stitch_size: float = field(default=0.0, metadata={"help": "with stitch_gap: two tracks are stitched only where each of their "
                                                              "length, width and height (at their last detections) differ by at "
                                                              "most this many standard deviations of the difference, by the "
                                                              "filters' size variances there (so that two walkers of different "
                                                              "heights are not taken for one); 0: off", "range": (0.0, 100.0),
                                                              "strict_lower": False})
    stitch_tentative: int = field(default=0, metadata={"help": "with stitch_gap: a track never confirmed, of at most this many "
                                                               "detections, may be stitched before a confirmed track's start or "
                                                               "after its end (the object's first or last sightings, too unsure to "
                                                               "confirm a track of their own); 0: off", "range": (0, 10000),
                                                               "strict_lower": False})
    stitch_back: bool = field(default=False, metadata={"help": "with stitch_gap: also stitch where the later track, taken back at "
                                                               "its velocity near its start (its last detection within "
                                                               "straight_window_s of its first), was near the earlier one's end "
                                                               "(the earlier track may be too short to have a velocity)"})
    min_iou: float = field(default=0.01, metadata={"help": "smallest BEV IoU for a match with --cost iou", "range": (0, 1.0)})
    min_hits: int = field(default=2, metadata={"help": "detections before a track is confirmed (reported); 0: never by count "
                                                       "alone (only confirm_hits sure detections confirm it)", "range": (0, 100),
                                                       "strict_lower": False})
    max_age: int = field(default=5, metadata={"help": "frames a confirmed track coasts without a detection before it is deleted", "range": (0, 1000), "strict_lower": False})
    max_age_tentative: int = field(default=1, metadata={"help": "frames a tentative track may miss before it is deleted", "range": (0, 100), "strict_lower": False})
    output_coast: int = field(default=0, metadata={"help": "coasted (predicted) frames still reported after a track's last detection", "range": (0, 1000), "strict_lower": False})
    high_score: float = field(default=0.0, metadata={"help": "two-stage association (ByteTrack): detections scoring below this are "
                                                            "matched only to the tracks no higher-scoring detection took, and never "
                                                            "start a track; 0: one association for all", "range": (0.0, 1.0),
                                                            "strict_lower": False})
    birth_score: float = field(default=0.3, metadata={"help": "smallest detection score that starts a track (any score may update one)", "range": (0.0, 1.0), "strict_lower": False})
    confirm_score: float = field(default=1.5, metadata={"help": "a track with confirm_hits detections scoring at least this is "
                                                                "confirmed, without min_hits (above 1: never)", "range": (0.0, 1.5), "strict_lower": False})
    confirm_hits: int = field(default=1, metadata={"help": "detections scoring at least confirm_score that confirm a track (1: its "
                                                           "first sure one, at birth; more: a score history, which a lone false "
                                                           "box with a high score seldom has)", "range": (1, 100)})
    birth_score_pedestrian: float = field(default=-1.0, metadata={"help": "birth_score for pedestrians; -1: birth_score",
                                                                  "range": (-1.0, 1.0), "strict_lower": False})
    confirm_score_pedestrian: float = field(default=-1.0, metadata={"help": "confirm_score for pedestrians; -1: confirm_score",
                                                                    "range": (-1.0, 1.5), "strict_lower": False})
    backfill: bool = field(default=True, metadata={"help": "report a confirmed track's tentative frames too (offline tracking)"})
    interpolate: bool = field(default=True, metadata={"help": "offline: a track's missed frames between two detections are reported, "
                                                               "interpolated between them (else only output_coast predicted ones)"})
    max_gap_fill: int = field(default=1000, metadata={"help": "with interpolate: only a track's gaps of up to this many frames are reported "
                                                              "(longer ones keep the track's id but report nothing inside)", "range": (0, 100000), "strict_lower": False})
    straight_gap: float = field(default=0.0, metadata={"help": "with interpolate: a gap longer than max_gap_fill is still filled where "
                                                             "the track's velocity from its detections in the second before and "
                                                             "the second after the gap keeps the straight fill within this "
                                                             "distance of a path at those velocities (it walked straight on), m; "
                                                             "0: off", "range": (0.0, 50.0), "strict_lower": False})
    straight_gap_pedestrian: float = field(default=-1.0, metadata={"help": "straight_gap for pedestrians (who turn and stop "
                                                                          "more than vehicles while unseen); -1: straight_gap",
                                                                          "range": (-1.0, 50.0), "strict_lower": False})
    straight_window_s: float = field(default=1.0, metadata={"help": "with straight_gap: the track's speeds before and after a gap come "
                                                                   "from its detections within this long of the gap (at least 2 "
                                                                   "frames; on each side they must span half of it); with "
                                                                   "stitch_back, a track's speed near its start, s",
                                                                   "range": (0.0, 100.0)})
    still_gap: float = field(default=0.0, metadata={"help": "with interpolate: a gap longer than max_gap_fill is still filled where "
                                                          "the detections either side of it lie within this distance of each "
                                                          "other (the object stood still while unseen: a parked car, a waiting "
                                                          "pedestrian), m; 0: off", "range": (0.0, 50.0), "strict_lower": False})
    gap_clearance: float = field(default=0.0, metadata={"help": "with still_gap or straight_gap: such a long gap is not filled where "
                                                               "another track took a detection of its class within this distance "
                                                               "of the fill during the gap (the object was seen elsewhere: it "
                                                               "did not stand still or go straight on), m; 0: off",
                                                               "range": (0.0, 50.0), "strict_lower": False})
    frame_period: float = field(default=0.1, metadata={"help": "seconds between frames (KITTI and the UAV simulator: 10 Hz)", "range": (0, 100.0)})

    def __post_init__(self):
        _params.validate(self)
        if self.filter not in ("ukf", "ekf", "kf"):
            raise ParameterError(f"TrackerParams.filter = {self.filter!r}; use ukf, ekf or kf")
        if self.cost not in ("distance", "iou"):
            raise ParameterError(f"TrackerParams.cost = {self.cost!r}; use distance or iou")
        if self.output_coast > self.max_age:
            raise ParameterError(f"TrackerParams.output_coast = {self.output_coast} is out of range: must be <= max_age ({self.max_age})")
        for name in ("birth_score_pedestrian", "confirm_score_pedestrian", "stitch_growth", "straight_gap_pedestrian",
                     "hold_gate_pedestrian", "stitch_growth_pedestrian"):
            if -1.0 < getattr(self, name) < 0.0:
                raise ParameterError(f"TrackerParams.{name} = {getattr(self, name)} is out of range: -1 (the other setting's value) or >= 0")

    @property
    def early_frames(self) -> int:
        """Frames near a track's start whose last detection gives its early velocity (stitch_back):
        ``straight_window_s`` at ``frame_period``, at least 1."""
        return max(int(round(self.straight_window_s / self.frame_period)), 1)

    def class_gates(self, cls: str) -> tuple[float, float, float]:
        """(distance gate, hold gate, stitching gate growth) of class ``cls``, the pedestrians' own where set."""
        stitch_growth = self.gate_growth if self.stitch_growth < 0 else self.stitch_growth
        if cls in PEDESTRIAN_CLASSES:
            return (self.gate_pedestrian, self.hold_gate if self.hold_gate_pedestrian < 0 else self.hold_gate_pedestrian,
                    stitch_growth if self.stitch_growth_pedestrian < 0 else self.stitch_growth_pedestrian)
        return self.gate_car, self.hold_gate, stitch_growth

    def class_scores(self, cls: str) -> tuple[float, float]:
        """(birth score, confirm score) of class ``cls``."""
        if cls in PEDESTRIAN_CLASSES:
            return (self.birth_score if self.birth_score_pedestrian < 0 else self.birth_score_pedestrian,
                    self.confirm_score if self.confirm_score_pedestrian < 0 else self.confirm_score_pedestrian)
        return self.birth_score, self.confirm_score


# Tuned settings beside the declared (KITTI-tuned) defaults: {name: ({TrackerParams field: value},
# {FilterParams field: value})}. "uav": tuned on simulated flights 311-316, 411-416 and 471-482 under
# the issue's noise protocol, in the world frame, scored against the visible truth (the boxes a scan
# shows required, the seed paper's labels). The flights: benchmarks/uav_flights.sh (`curbside simulate
# uav --seed N --frames 100`, the other options at their defaults). The shipped preset is session 19's;
# reproduce it (X holds flights 471-482, made in session 19 as tuning flights only):
#   curbside evaluate tracking --uav F/421 --seeds 0 --tune-on F/31{1..6} F/41{1..6} X/47{1..9} X/48{0..2} --tune-seeds 0 1 2 --tune-from uav
# (coordinate descent from session 17's preset over the grid UAV_TUNINGS["uav"] of
# curbside.evaluation.tracking; objective, the mean of car and pedestrian MOTA on the 24 flights, noise
# seeds 0-2, quick_mota: session 18's preset 0.9598 -> 0.9609; its changes: pedestrian gate 2.0 -> 1.5
# m, hold_gate 1.0 -> 1.5 m, stitch_growth 0.5 -> 0.75 m/s.)
# Session 20's retune, NOT shipped (the lead's decision: it lost on the held-out checks, below):
# `--tune-from uav-s20` (the grid with the three options of session 20) moved the objective 0.9609 ->
# 0.9619 (330 CPU-s at load 11-12) with these changes against session 19's preset: stitch_size 2 sigmas (new: a stitch needs the two tracks' sizes to agree,
# 0.9564 -> 0.9572 where the descent took it), the pedestrians' own hold gate 1.5 m with the cars' back
# at 1.0 m (new: session 19's shared 1.5 m cost cars FP 22 -> 45 on flights 461-466), still_gap 0.5 ->
# 1.0 m, stitch_growth 0.75 -> 0.5 m/s and pedestrian gate 1.5 -> 2.0 m, session 17's and 18's values.
# The descent left stitch_growth_pedestrian at -1 (the shared growth) and straight_gap_pedestrian at -1.)
# Session 20's checks of that retune, noise seeds 0-2, UKF, `curbside evaluate tracking --uav ... --config uav` from a
# git archive of f729951, session 19's preset (shipped) beside it under the same code: dev flights 441-446 + 451-456
# (looked at, not tuned on) car MOTA 0.982 / pedestrian 0.897 (session 19's 0.982 / 0.904; its preset
# with stitch_size 2 alone: 0.982 / 0.907, pedestrian FP 192 -> 172); fresh flights 491-496, scored once
# at session 20's end: car 0.970 / pedestrian 0.955 (session 19's 0.974 / 0.953; car FP 63 -> 83; EKF
# 0.975 / 0.959, KF 0.973 / 0.959). After that score, one change at a time on session 19's preset (a
# second look at 491-496, nothing changed after it): the cars' hold gate 1.5 -> 1.0 m alone gives car FP
# 63 -> 84 (0.974 -> 0.970), so the narrower car hold gate, not a wider one, cost cars here; stitch_size
# alone: car 0.974, pedestrian 0.953 -> 0.954. The retune lost 3 of the 4 held-out figures (dev pedestrian
# 0.904 -> 0.897, fresh car 0.974 -> 0.970) for +0.001 on its tuning flights, so session 19's values stay;
# stitch_size 2 on them (dev +0.003 pedestrian) is the candidate to decide on the tuning flights and score
# on unseen flights 501-506.
# Session 18
# added: a lone unsure box (one detection, too unsure to confirm a track) is taken as the first or last
# sighting of a confirmed track that starts or ends where it would be (stitch_tentative 1); a long gap
# whose two ends lie within still_gap (0.5 m) is filled (the object stood still: parked cars, waiting pedestrians),
# unless another track saw the object within 3 m of the fill meanwhile (gap_clearance: it had walked
# off and back); the stitch's backward hypothesis (stitch_back; the 24-flight tuning keeps it, and it
# gains car MOTA on 441-446 and 451-456 too). Looks each flight set has had: 421-426 (sessions 15-17
# compared presets on them) and 431-436 (sessions 16-17) are seen; 441-446 were scored in sessions
# 17-19 and 451-456 in sessions 18-19 (dev flights: session 19 looked at their errors; quick_mota,
# session 18's preset -> session 19's: pedestrian 0.901 -> 0.924 on 441-446, 0.887 -> 0.889 on 451-456; car
# 0.977 -> 0.977, 0.985 -> 0.985); 461-466 once, at session 19's end, session 19's preset fixed before
# (`curbside evaluate tracking --uav 461..466 --config uav`, noise seeds 0-2, UKF, from a git archive of
# 0066e2f): car MOTA 0.973, pedestrian 0.928 (session 18's preset under the same code: 0.979 / 0.923:
# the wider hold gate and stitching gate cost cars, FP 22 -> 45; EKF 0.970 / 0.928, KF 0.970 / 0.928).
# The rosette leaves objects unseen for many frames, hence the long life, the widening gate, the
# quickly fading acceleration, the hold gate (a pedestrian that stood still while unseen is found where
# it was), the stitching of a track lost for up to 15 s to the one that starts where it would be and
# the filling of gaps longer than 2 s where the track went straight on or stood still; a sure
# detection (score >= 0.6, above the false positives' range) confirms a track at once, an unsure one
# waits up to 8 frames for a second, and one under 0.4 only extends a track no surer box took
# (two-stage association).
PRESETS = {
    "kitti": ({}, {}),
    "uav": ({"gate_car": 4.0, "gate_pedestrian": 1.5, "min_hits": 2, "confirm_score": 0.6, "max_age_tentative": 8, "max_age": 100,
             "output_coast": 0, "birth_score": 0.3, "interpolate": True, "gate_growth": 0.25, "max_gap_fill": 20, "hold_gate": 1.5,
             "stitch_gap": 150, "stitch_growth": 0.75, "straight_gap": 3.0, "high_score": 0.4, "stitch_tentative": 1,
             "still_gap": 0.5, "gap_clearance": 3.0, "stitch_back": True},
            {"jerk": 16.0, "init_velocity": 15.0, "accel_time": 0.25}),
    # "uav-pointrcnn": the boxes of the default `curbside detect FLIGHT OUT --model pointrcnn` at 4bb3ada
    # (packaged weights sha256 13407794..., 4 inference views, pedestrian footprint 0.94, ped_crown 0.5:
    # a pedestrian under a tree crown scores half, default since e3460b4; no --car-cell: its boxes tracked
    # worse on flights 311-314 in session 18) on flights 311-316, 411-416 and 421-426 (18 flights: on the
    # 12 tuning flights alone session 18's descent turned interpolation on, which filled the gaps between
    # the false pedestrians that flights 421-426 hold many more of), visible truth.
    # Reproduce it (session 19; DET holds one `curbside detect` output per flight, named as the flight):
    #   curbside evaluate tracking --uav F/431 --detections DET --tune-on F/31{1..6} F/41{1..6} F/42{1..6} --tune-from uav-pointrcnn
    # (coordinate descent from session 17's preset over UAV_TUNINGS["uav-pointrcnn"]: objective 0.632 ->
    # 0.6645 on the 18 flights; session 18's preset on these boxes 0.657; on the 12 tuning flights car
    # MOTA 0.661 -> 0.665, pedestrian 0.732 -> 0.731 against session 18's preset).
    # A detector's pedestrian box lies within 0.1 m of the walker (MOTP), its false ones scatter: the
    # 0.4 m pedestrian gate keeps false boxes from feeding a track; two boxes scoring >= 0.75 confirm a
    # track, a box from 0.3 may start one and wait up to 16 frames for them (min_hits 0: never confirmed
    # by count alone); short-lived tracks, reported only where detected; stitching keeps the ids of the
    # many tracks a missed detection ends, and takes up to 4 boxes of a never-confirmed track as a
    # confirmed one's first or last sightings. Scored once on flights 461-466 (session 19's end, boxes of
    # the same detector and options; `--uav 461..466 --detections DET --config uav-pointrcnn`, UKF): car
    # MOTA 0.582, pedestrian 0.770 (session 18's preset on the same boxes: 0.558 / 0.763; car FN 576 of
    # 1392 truth boxes, most of them cars the detector missed). Those boxes were detected at 4bb3ada,
    # before pointrcnn's car_fit; re-detected at 1c0b227 (car_fit on, today's default) and tracked with
    # this preset, a second look at 461-466 with the preset fixed: UKF car 0.582, pedestrian 0.770 again
    # (car FN 569; /work/data/s19/lead/carfit, lead, session 19). Session 18's preset (confirm 1 box >= 0.8,
    # birth 0.45, 24 frames, no tentative stitch, jerk 16), on its boxes without ped_crown, scored once on
    # flights 451-456: car MOTA 0.664, pedestrian 0.708; 441-446: 0.572 / 0.781. Fresh flights 491-496, scored
# once at session 20's end (boxes of `curbside detect F --model pointrcnn` from a git archive of da91111,
# tracked from f729951; this preset unchanged since session 19): UKF car 0.651, pedestrian 0.827.
    "uav-pointrcnn": ({"gate_car": 4.0, "gate_pedestrian": 0.4, "min_hits": 0, "confirm_score": 0.75, "confirm_hits": 2,
                       "max_age_tentative": 16, "max_age": 12, "output_coast": 0, "birth_score": 0.3,
                       "interpolate": False, "gate_growth": 2.0, "max_gap_fill": 20, "hold_gate": 0.0, "stitch_gap": 100,
                       "high_score": 0.4, "stitch_back": True, "stitch_tentative": 4},
                      {"jerk": 8.0, "init_velocity": 15.0, "accel_time": 0.0}),
}


def preset_params(name: str | None, tracker: dict | None = None, filt: dict | None = None) -> tuple:
    """(TrackerParams, FilterParams) of preset ``name`` (None: the declared defaults), with the given
    ``tracker`` / ``filt`` fields on top."""
    if name is not None and name not in PRESETS:
        raise ParameterError(f"unknown tracking preset {name!r}; use one of {', '.join(PRESETS)}")
    t, f = PRESETS[name] if name else ({}, {})
    return TrackerParams(**{**t, **(tracker or {})}), FilterParams(**{**f, **(filt or {})})


@dataclass
class TrackRecord:
    """One reported box of one track: frame, id, class, box (x y z theta l w h), velocity, score."""

    frame: int
    track_id: int
    cls: str
    box: np.ndarray
    velocity: np.ndarray
    score: float
    detected: bool


def assign(cost, gate) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian assignment (scipy) on ``cost`` (t, d); pairs whose cost exceeds ``gate`` (scalar or
    per-row) or is infinite are dropped. Returns matched (rows, cols)."""
    if cost.size == 0:
        return np.empty(0, int), np.empty(0, int)
    gate = np.broadcast_to(np.asarray(gate, dtype=np.float64).reshape(-1, 1), cost.shape)
    allowed = np.isfinite(cost) & (cost <= gate)
    # imported here: scipy.optimize costs ~1 s to import, which `curbside --help` (it reads this
    # module's TrackerParams for the track options) should not pay; after the first call it is a lookup
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(np.where(allowed, cost, _FAR))
    keep = allowed[rows, cols]
    return rows[keep], cols[keep]


class Tracker:
    """Online multi-object tracker; feed frames in order with :meth:`step`, read :attr:`records`."""

    def __init__(self, params: TrackerParams | None = None, filter_params: FilterParams | None = None):
        self.params = params or TrackerParams()
        self.filter = make_filter(self.params.filter, filter_params)
        d = self.filter.dim_x
        self.x = np.zeros((0, d))
        self.P = np.zeros((0, d, d))
        self.cls = np.zeros(0, dtype=np.int64)
        self.hits = np.zeros(0, dtype=np.int64)
        self.misses = np.zeros(0, dtype=np.int64)
        self.out_id = np.zeros(0, dtype=np.int64)  # -1 while tentative
        self.score_sum = np.zeros(0)
        self.sure_hits = np.zeros(0, dtype=np.int64)  # detections scoring at least the class's confirm score
        self.last_seen = np.zeros((0, 2))  # ground-plane position after each track's last update
        self.key = np.zeros(0, dtype=np.int64)
        self._class_names: list[str] = []
        self._class_gate: list[float] = []
        self._class_hold: list[float] = []
        self._class_stitch_growth: list[float] = []
        self._class_birth: list[float] = []
        self._class_confirm: list[float] = []
        self._next_key = 0
        self._next_id = 1
        self.last_frame: int | None = None
        self._rows: list[tuple] = []  # per frame: arrays of what was reported (see :attr:`records`)
        self._id_of_key: dict[int, int] = {}  # internal key -> reported id, once confirmed

    def _class_codes(self, names) -> np.ndarray:
        codes = np.empty(len(names), dtype=np.int64)
        for k, name in enumerate(names):
            if name not in self._class_names:
                self._class_names.append(name)
                gate, hold, stitch_growth = self.params.class_gates(name)
                self._class_gate.append(gate)
                self._class_hold.append(hold)
                self._class_stitch_growth.append(stitch_growth)
                birth, confirm = self.params.class_scores(name)
                self._class_birth.append(birth)
                self._class_confirm.append(confirm)
            codes[k] = self._class_names.index(name)
        return codes

    def _cost(self, boxes, det_cls) -> tuple[np.ndarray, np.ndarray]:
        pred = self.filter.boxes(self.x)
        if self.params.cost == "distance":
            cost = np.hypot(pred[:, None, 0] - boxes[None, :, 0], pred[:, None, 1] - boxes[None, :, 1])
            # misses: frames missed in a row before this one (0 for a track updated last frame)
            gate = np.asarray(self._class_gate)[self.cls] + self.params.gate_growth * self.params.frame_period * np.maximum(self.misses, 0)
            hold = np.asarray(self._class_hold)[self.cls][:, None]
            if (hold > 0).any():  # a second hypothesis: it stood still where it was last seen
                held = np.hypot(self.last_seen[:, None, 0] - boxes[None, :, 0], self.last_seen[:, None, 1] - boxes[None, :, 1])
                # within the hold gate it counts at the extrapolation's gate, so the extrapolation still wins ties
                near = (held <= hold) & (hold > 0)
                cost = np.where(near, np.minimum(cost, held * gate[:, None] / np.where(hold > 0, hold, 1.0)), cost)
        else:
            from .iou import iou_bev

            cost = 1.0 - iou_bev(pred, boxes)
            gate = np.full(len(pred), 1.0 - self.params.min_iou)
        cost[self.cls[:, None] != det_cls[None, :]] = np.inf
        return cost, gate

    def step(self, frame: int, boxes, classes, scores=None) -> None:
        """Advance to ``frame`` (an integer after the last one) with its detections.

        Parameters
        ----------
        frame : frame number; gaps are allowed (tracks coast through them).
        boxes : (m, 7) detections ``x y z theta l w h`` in the tracker's frame; m may be 0.
        classes : m class names.
        scores : m detection scores (default 1).
        """
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
        scores = np.ones(len(boxes)) if scores is None else np.asarray(scores, dtype=np.float64).reshape(-1)
        if len(classes) != len(boxes) or len(scores) != len(boxes):
            raise DataError(f"frame {frame}: {len(boxes)} boxes, {len(classes)} classes and {len(scores)} scores; they must match")
        if self.last_frame is not None and frame <= self.last_frame:
            raise DataError(f"frame {frame} comes after frame {self.last_frame}: frames must be in increasing order")
        det_cls = self._class_codes(classes)
        if len(self.x):
            steps = 1 if self.last_frame is None else frame - self.last_frame
            self.x, self.P = self.filter.predict(self.x, self.P, steps * self.params.frame_period)
        cost, gate = self._cost(boxes, det_cls) if len(self.x) and len(boxes) else (np.zeros((len(self.x), len(boxes))), 0.0)
        rows, cols = self._associate(cost, gate, scores)
        if len(rows):
            self.x[rows], self.P[rows] = self.filter.update(self.x[rows], self.P[rows], boxes[cols])
            self.last_seen[rows] = self.x[rows, :2]
        matched = np.zeros(len(self.x), bool)
        matched[rows] = True
        self.hits[rows] += 1
        self.misses[rows] = 0
        self.score_sum[rows] += scores[cols]
        self.sure_hits[rows] += scores[cols] >= np.asarray(self._class_confirm)[self.cls[rows]]
        self.misses[~matched] += 1
        self.last_frame = frame
        self._confirm_and_report(frame, matched, rows, cols, scores)
        self._delete()
        # a mask, not setdiff1d: its sort costs more than the frame's arithmetic; with two stages only sure boxes are born
        born = scores >= self.params.high_score if self.params.high_score > 0 else np.ones(len(boxes), bool)
        born[cols] = False
        if born.any():
            self._birth(frame, boxes[born], det_cls[born], scores[born])

    def _associate(self, cost, gate, scores) -> tuple[np.ndarray, np.ndarray]:
        """Matched (track rows, detection columns): one Hungarian assignment, or with ``high_score`` two,
        the sure detections first and the unsure ones to the tracks left over (ByteTrack's second
        association: an unsure box does not take a track from a sure one, nor start a false track)."""
        if self.params.high_score <= 0 or not cost.size:  # off: any score, negative logits too, in one association
            return assign(cost, gate)
        low = scores < self.params.high_score
        if not low.any():
            return assign(cost, gate)
        gate = np.broadcast_to(np.asarray(gate, dtype=np.float64).reshape(-1), (len(cost),))
        high = np.flatnonzero(~low)
        rows, cols = assign(cost[:, high], gate)
        left = np.ones(len(cost), bool)
        left[rows] = False
        left, low = np.flatnonzero(left), np.flatnonzero(low)
        rows2, cols2 = assign(cost[np.ix_(left, low)], gate[left])
        return np.concatenate([rows, left[rows2]]), np.concatenate([high[cols], low[cols2]])

    def _confirm_and_report(self, frame, matched, rows, cols, scores) -> None:
        p = self.params
        newly = (self.out_id < 0) & (((p.min_hits > 0) & (self.hits >= p.min_hits)) | (self.sure_hits >= p.confirm_hits))
        for k in np.flatnonzero(newly):
            self.out_id[k] = self._next_id
            self._id_of_key[int(self.key[k])] = self._next_id
            self._next_id += 1
        if p.interpolate:  # every live track: which of its missed frames lie inside the track is known at the end
            report = np.arange(len(self.x))
        else:
            report = np.flatnonzero(matched | ((self.out_id >= 0) & (self.misses <= p.output_coast)))
        det_score = np.full(len(self.x), np.nan)
        det_score[rows] = scores[cols]
        # a coasted box carries its track's mean detection score
        score = np.where(matched[report], det_score[report], self.score_sum[report] / np.maximum(self.hits[report], 1))
        self._rows.append((np.full(len(report), frame), self.key[report], self.out_id[report] >= 0, matched[report],
                           self.cls[report], self.x[report, :7], self.filter.velocity(self.x[report]), score,
                           self.P[report[:, None], _SIZE, _SIZE]))

    @property
    def records(self) -> list[TrackRecord]:
        """Reported boxes so far: confirmed tracks' frames (and, with ``backfill``, their tentative
        ones); with ``interpolate``, the missed frames inside each track too."""
        if not self._rows:
            return []
        frame, key, confirmed, detected, cls, box, vel, score, size_var = (np.concatenate(c) for c in zip(*self._rows))
        out_id = np.array([self._id_of_key.get(int(k), -1) for k in key], dtype=np.int64)
        p = self.params
        if p.stitch_gap > 0:  # offline: a track lost and found again a few frames on keeps its id
            from .stitch import stitch

            names = ("frame", "key", "confirmed", "detected", "cls", "box", "vel", "score", "out_id")
            cols = stitch({**dict(zip(names, (frame, key, confirmed, detected, cls, box, vel, score, out_id))), "size_var": size_var},
                          np.asarray(self._class_gate), np.asarray(self._class_stitch_growth), p)
            frame, key, confirmed, detected, cls, box, vel, score, out_id = (cols[n] for n in names)
        if p.interpolate:
            keep = self._interpolate(frame, key, confirmed, detected, cls, box, vel, out_id)
        else:
            keep = confirmed | (p.backfill & (out_id >= 0) & detected)
        return [TrackRecord(int(frame[k]), int(out_id[k]), self._class_names[cls[k]], box[k].copy(), vel[k].copy(),
                            float(score[k]), bool(detected[k])) for k in np.flatnonzero(keep)]

    def _interpolate(self, frame, key, confirmed, detected, cls, box, vel, out_id) -> np.ndarray:
        """Rows kept in ``interpolate`` mode; the boxes of missed frames inside a track are replaced
        (in place) by linear interpolation between the detections around them."""
        p = self.params
        keep = np.zeros(len(frame), bool)
        seen = np.flatnonzero(detected)
        seen = seen[np.argsort(frame[seen], kind="stable")]  # every track's detections, by frame (for gap_clearance)
        order = np.lexsort((frame, key))
        bounds = np.flatnonzero(np.diff(key[order])) + 1
        for idx in np.split(order, bounds):
            if not len(idx) or out_id[idx[0]] < 0:
                continue
            det = idx[detected[idx]]
            last = frame[det].max()
            shown = confirmed[idx] | p.backfill
            inside = frame[idx] < last
            trailing = ~detected[idx] & ~inside & confirmed[idx] & (frame[idx] - last <= p.output_coast)
            keep[idx] = (detected[idx] & shown) | trailing
            gaps = idx[~detected[idx] & inside]
            if len(gaps):
                after = np.searchsorted(frame[det], frame[gaps])
                a, b = det[after - 1], det[after]
                short = frame[b] - frame[a] - 1 <= p.max_gap_fill  # longer gaps keep the id but show nothing
                longer = ~short
                limit = self._straight_limit(cls[idx[0]])
                if limit > 0 and longer.any():  # ... unless the track went straight on through them
                    short |= self._straight(frame, box, det, a, b, limit)
                if p.still_gap > 0:  # ... or stood still
                    short |= np.hypot(*(box[b, :2] - box[a, :2]).T) <= p.still_gap
                w = ((frame[gaps] - frame[a]) / (frame[b] - frame[a]))[:, None]
                turn = (box[b, 3] - box[a, 3] + np.pi) % (2 * np.pi) - np.pi
                box[gaps] = box[a] + w * (box[b] - box[a])
                box[gaps, 3] = (box[a, 3] + w[:, 0] * turn + np.pi) % (2 * np.pi) - np.pi
                vel[gaps] = vel[a] + w * (vel[b] - vel[a])
                if p.gap_clearance > 0 and (short & longer).any():  # ... and nothing says it was elsewhere
                    short[short & longer] &= ~self._claimed(gaps[short & longer], a[short & longer], frame, key, cls, box, seen)
                keep[gaps] = short & (confirmed[gaps] | p.backfill)
        return keep

    def _claimed(self, gaps, a, frame, key, cls, box, seen) -> np.ndarray:
        """Per gap row: whether another track took a detection of its class within ``gap_clearance`` of the
        row's filled box in its frame, for any row of the same gap (rows with the same ``a``)."""
        lo, hi = np.searchsorted(frame[seen], frame[gaps]), np.searchsorted(frame[seen], frame[gaps], side="right")
        hit = np.zeros(len(gaps), bool)
        for k in np.flatnonzero(hi > lo):
            other = seen[lo[k]:hi[k]]
            other = other[(cls[other] == cls[gaps[k]]) & (key[other] != key[gaps[k]])]
            hit[k] = len(other) > 0 and np.hypot(*(box[other, :2] - box[gaps[k], :2]).T).min() <= self.params.gap_clearance
        return np.isin(a, a[hit])

    def _straight_limit(self, code: int) -> float:
        """``straight_gap`` of class code ``code`` (``straight_gap_pedestrian`` for pedestrians, where set)."""
        p = self.params
        if self._class_names[code] in PEDESTRIAN_CLASSES and p.straight_gap_pedestrian >= 0:
            return p.straight_gap_pedestrian
        return p.straight_gap

    def _straight(self, frame, box, det, a, b, limit: float) -> np.ndarray:
        """Per gap row (bounded by detection rows ``a`` and ``b``): whether the straight fill stays within
        ``limit`` (the class's ``straight_gap``) of the path the track's speeds before and after the gap imply.

        The speeds come from the detections themselves (the earliest within ``straight_window_s`` before
        ``a``, the latest within it after ``b``), not from the filter, whose velocity at ``b`` the jump
        across the gap has already pulled towards the fill's own."""
        p = self.params
        window = max(int(round(p.straight_window_s / p.frame_period)), 2)
        fd = frame[det]
        pairs, row_pair = np.unique(np.column_stack([a, b]), axis=0, return_inverse=True)
        ok = np.zeros(len(pairs), bool)
        for k, (ra, rb) in enumerate(pairs):
            before = det[np.searchsorted(fd, frame[ra] - window)]
            after = det[np.searchsorted(fd, frame[rb] + window, side="right") - 1]
            if frame[ra] - frame[before] < window // 2 or frame[after] - frame[rb] < window // 2:
                continue  # too few detections around the gap to tell
            span = (frame[rb] - frame[ra]) * p.frame_period
            mean = (box[rb, :2] - box[ra, :2]) / span
            v_in = (box[ra, :2] - box[before, :2]) / ((frame[ra] - frame[before]) * p.frame_period)
            v_out = (box[after, :2] - box[rb, :2]) / ((frame[after] - frame[rb]) * p.frame_period)
            # the straight fill is furthest from a two-leg path at those speeds near the gap's middle
            ok[k] = 0.5 * span * max(np.hypot(*(v_in - mean)), np.hypot(*(v_out - mean))) <= limit
        return ok[row_pair.reshape(-1)]

    def _delete(self) -> None:
        p = self.params
        confirmed = self.out_id >= 0
        keep = np.where(confirmed, self.misses <= p.max_age, self.misses <= p.max_age_tentative)
        if keep.all():
            return
        for name in ("x", "P", "cls", "hits", "misses", "out_id", "score_sum", "sure_hits", "last_seen", "key"):
            setattr(self, name, getattr(self, name)[keep])

    def _birth(self, frame, boxes, det_cls, scores) -> None:
        new = scores >= np.asarray(self._class_birth)[det_cls]
        if not new.any():
            return
        boxes, det_cls, scores = boxes[new], det_cls[new], scores[new]
        x, P = self.filter.initiate(boxes)
        n = len(boxes)
        keys = np.arange(self._next_key, self._next_key + n)
        self._next_key += n
        self.x = np.concatenate([self.x, x])
        self.P = np.concatenate([self.P, P])
        self.cls = np.concatenate([self.cls, det_cls])
        self.hits = np.concatenate([self.hits, np.ones(n, np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(n, np.int64)])
        self.out_id = np.concatenate([self.out_id, -np.ones(n, np.int64)])
        self.score_sum = np.concatenate([self.score_sum, scores])
        sure = scores >= np.asarray(self._class_confirm)[det_cls]
        self.sure_hits = np.concatenate([self.sure_hits, sure.astype(np.int64)])
        self.last_seen = np.concatenate([self.last_seen, x[:, :2]])
        self.key = np.concatenate([self.key, keys])
        # confirmed at birth: every track with min_hits 1, else (with confirm_hits 1) those of a sure detection
        at_birth = (self.params.min_hits == 1) | (sure & (self.params.confirm_hits <= 1))
        self._rows.append((np.full(n, frame), keys, at_birth, np.ones(n, bool), det_cls, x[:, :7], np.zeros((n, 3)), scores.copy(),
                           P[:, _SIZE, _SIZE]))
        for k in len(self.x) - n + np.flatnonzero(at_birth):
            self.out_id[k] = self._next_id
            self._id_of_key[int(self.key[k])] = self._next_id
            self._next_id += 1


def track_frames(frames, params: TrackerParams | None = None, filter_params: FilterParams | None = None) -> list[TrackRecord]:
    """Track a sequence: ``frames`` yields (frame, boxes (m, 7), classes, scores) in frame order.

    Returns the reported boxes sorted by frame, then track id."""
    tracker = Tracker(params, filter_params)
    for frame, boxes, classes, scores in frames:
        tracker.step(int(frame), boxes, classes, scores)
    return sorted(tracker.records, key=lambda r: (r.frame, r.track_id))

"""Inference settings of the ``pointrcnn`` detector (:mod:`.learned.pointrcnn`), apart from the learned
package so that the command line declares its options without importing numba or torch (as
:mod:`curbside.evaluation.detection_params` does for the evaluation)."""
from __future__ import annotations

from dataclasses import dataclass, field

from .. import params as _params
from ..errors import ParameterError


#: the test-time views of a proposal's crop, in order: (turned by pi, mirrored across its x axis)
VIEWS = ((False, False), (False, True), (True, False), (True, True))


@dataclass(frozen=True)
class RefineInferenceParams:
    """How ``pointrcnn`` refines at inference (not stored with the weights: any weights take any value).

    ``views`` > 1 is test-time augmentation: each proposal's crop is also refined mirrored across the
    proposal's x axis (2), and turned by pi with and without the mirror (4), which are the same box
    seen otherwise; the residuals are turned back and averaged with the confidence logits. The crop is
    cut once, so a view costs one more pass of the network, not of the proposals.

    ``ped_footprint`` < 1 shrinks the refined pedestrians' footprint. From one to five hits a walker's
    size cannot be told, and the network regresses the common 0.45 m; the simulated walkers are
    0.35-0.47 m, and a box 6 % smaller reaches IoU 0.55 with more of the narrow ones (validation,
    matched pedestrians narrower than 0.42 m: 71 % -> 81 %) for fewer of the others (85 % -> 83 %).

    Validation (seed % 5 == 1, 228 frames; the packaged weights), AP11 car / pedestrian:
    views 1: 70.59 / 61.61; views 2: 71.50 / 62.75; views 4: 71.55 / 63.19; views 4 and footprint 0.94:
    71.55 / 65.14 (R40 68.58 / 59.91 -> 71.20 / 64.54). 0.94 was the best of 0.91-1.0 on each half of
    those frames (seeds // 5 odd or even: +3.2 and +1.0 pedestrian AP11 against 1.0).
    Scored once on test seeds (session 17's rebuild, seeds 10000-10999 with seed % 5 == 0, 888 frames;
    the fa988d2 weights): views 4 and footprint 0.94 give AP11 car / pedestrian 69.24 / 65.59, R40
    67.54 / 66.44; views 1 and footprint 1.0 give 62.18 / 63.77, R40 64.97 / 62.92 (the car AP11 jump
    is mostly the car recall crossing the 0.7 recall point: 0.686 -> 0.706). On one thread 4 views cost
    46.5 CPU-ms a frame against 33.9-37.9 for one (``benchmarks/learned_detector_bench.py``).

    ``car_cell`` > 0 adds a third proposal pass, cars only: the first pass's rules on a finer clustering
    grid (:func:`~curbside.detection.learned.pointrcnn.fine_proposal_params`). On the rebuilt validation
    frames (session 17: seeds 10000-10999 with seed % 20 == 1, 248 frames) 69 of 803 cars had no
    proposal, a dozen of them two cars side by side in one 0.5 m cluster too wide for a car; 0.25 m
    covers 13 more (91.4 -> 93.0 %) and lifts car R40 71.45 -> 73.28 (AP11 71.77 -> 71.75; 0.2 m:
    73.35 / 71.70; 0.3 m: 71.50 / 71.78); on the other validation seeds (seed % 20 in {6, 11, 16},
    699 frames), checked after the choice, 0.25 m gives car R40 68.46 -> 70.55, AP11 70.71 -> 70.82.
    Scored once on the test frames above: car AP11 69.24 -> 70.03,
    R40 67.54 -> 67.87, pedestrians unchanged; 46.5 -> 53.9 CPU-ms a frame. Off by default: the
    tracker's ``uav-pointrcnn`` preset was tuned on the boxes without it. Together with ``car_fit`` (session
    20, the 248 frames above, ``--detector "cell=pointrcnn,car_cell=0.25"``): car AP11 72.12 -> 72.07, R40
    74.13 -> 76.04, car recall at IoU 0.7 0.775 -> 0.781; not scored on test.

    ``ped_crown`` < 1 lowers the score of a refined pedestrian that stands under a tree crown (a point
    more than ``crown_height`` = 2.5 m over the ground within ``crown_radius`` = 1 m); the crops stop below
    the crown, so the network cannot tell a trunk from a walker.
    Session 18, validation (session 17's rebuild, seed % 20 == 1, 248 frames, where it was chosen; the
    packaged weights): pedestrian AP11 64.82 -> 66.28, R40 64.32 -> 65.82, at IoU 0.5 72.96 -> 74.94
    (0.3: 66.30 / 65.82; 0.7: 66.10 / 65.59; a 0.6 m radius or 3 m height: the same within 0.01);
    checked after the choice on the other validation seeds (seed % 20 in {6, 11, 16}, 699 frames):
    65.52 -> 66.87, R40 64.97 -> 66.24. Scored once on the 888 test frames above: pedestrian AP11
    65.59 -> 66.75, R40 66.44 -> 67.62, at IoU 0.5 73.95 -> 75.16; augmented test 54.25 -> 54.87.
    Boxes and cars do not change, only those pedestrians' scores.
    ``car_fit`` > 0 moves each refined car off the ground hits around it (:mod:`~curbside.detection.learned.free_space`:
    a car hides the ground under its footprint; a far car's one or two scan lines fix its box along them, not
    across). Session 19, validation (session 17's rebuild, seed % 20 == 1, 248 frames, where reach 1 m, inset
    0.3 m and spread 0.1 m were chosen; the packaged weights): car AP11 71.77 -> 72.12, R40 71.45 -> 74.13, car
    recall at IoU 0.7 0.743 -> 0.775 (inset 0.2 / 0.4: R40 73.98 / 74.04; spread 0.05 / 0.15 / 0.3: 74.00 / 73.97 /
    73.75; the nearest cheapest offset instead of the mean: 73.89); checked after the choice on seed % 20 in
    {6, 11, 16} (699 frames): AP11 70.71 -> 71.14, R40 68.46 -> 70.88, recall 0.722 -> 0.744. Scored once on the
    888 test frames above (commit 62a124c): car AP11 69.24 -> 70.30, R40 67.54 -> 69.52, recall 0.706 -> 0.726;
    augmented test 62.71 -> 70.12, R40 66.04 -> 68.16 (recall 0.699 -> 0.716 crosses the 0.7 recall point).
    Pedestrians do not change. On by default: the tracker's ``uav-pointrcnn`` preset was tuned on the boxes
    without it (``car_fit=0`` gives those).
    Keeping the pedestrians under crowns as proposals as well (session 17's try) was mixed with it
    (699 frames: AP11 66.87 -> 66.79, R40 66.24 -> 67.20, twice the pedestrian boxes) and is not kept."""

    views: int = field(default=4, metadata={"help": "test-time views averaged per proposal: 1 as is, 2 + mirrored, "
                                                    "4 + turned by pi (mirrored and not)", "range": (1, 4)})
    ped_footprint: float = field(default=0.94, metadata={
        "help": "a refined pedestrian's length and width are multiplied by this (1: as regressed)",
        "range": (0.5, 1.5)})
    ped_crown: float = field(default=0.5, metadata={
        "help": "a refined pedestrian's score is multiplied by this where points higher than crown_height above the "
                "ground lie within crown_radius of it (a tree crown: likely a trunk); 1: off", "range": (0.0, 1.0),
        "strict_lower": False})
    # the crops stop at RefineConfig.crop_above, so the network never sees the crown; on validation seeds most of the
    # pedestrian boxes scored 0.3-0.8 that lie on no walker have crown points over them (median 4 within 1 m), the hits
    # none (90th percentile 0): they are trunks. 0.6 m radius or 3 m height scored the same within 0.01 AP11
    crown_height: float = field(default=2.5, metadata={
        "help": "a point this high above the ground map is a crown point for ped_crown, m", "range": (0.5, 10.0)})
    crown_radius: float = field(default=1.0, metadata={
        "help": "a pedestrian with a crown point within this bird's-eye distance of its centre is under a crown "
                "(ped_crown), m", "range": (0.0, 5.0)})
    car_cell: float = field(default=0.0, metadata={
        "help": "a third proposal pass for cars only, the first pass's rules on this finer clustering cell, m "
                "(two cars side by side that merge on the first pass's 0.5 m grid come apart); 0: off",
        "range": (0.0, 0.5), "strict_lower": False})

    car_fit: float = field(default=1.0, metadata={
        "help": "each refined car is moved up to this far along and across its heading, to the offset whose footprint "
                "holds the fewest ground hits and leaves out the fewest of its points, m; 0: off", "range": (0.0, 3.0),
        "strict_lower": False})
    car_fit_inset: float = field(default=0.3, metadata={
        "help": "car_fit counts a ground hit only this far inside the footprint's edges, m", "range": (0.0, 1.0),
        "strict_lower": False})
    car_fit_spread: float = field(default=0.1, metadata={
        "help": "car_fit's new centre is the mean of the cheapest offsets weighted by a Gaussian of this sigma around "
                "the refined centre, m", "range": (0.01, 3.0)})
    # the rest of car_fit's settings were free_space's module constants until session 20 (same values, same boxes);
    # session 19 tuned reach, inset and spread only, these were set once by hand
    car_fit_step: float = field(default=0.05, metadata={
        "help": "car_fit tries offsets on a grid of this step along and across the heading, m", "range": (0.005, 0.5)})
    car_fit_slack: int = field(default=0, metadata={
        "help": "car_fit averages the offsets whose cost (ground hits inside plus car points outside) is at most this "
                "over the cheapest; 0: the cheapest only", "range": (0, 20), "strict_lower": False})
    car_fit_ground_top: float = field(default=0.3, metadata={
        "help": "for car_fit a point up to this above the ground map is a ground hit, higher an object point, m "
                "(as the crops' object height)", "range": (0.05, 1.0)})
    car_fit_ground_bottom: float = field(default=-0.5, metadata={
        "help": "car_fit ignores points further than this below the ground map (noise), m", "range": (-3.0, 0.0)})
    car_fit_ground_below: float = field(default=0.2, metadata={
        "help": "car_fit counts a ground hit only below the box's bottom plus this, m (a bumper's lowest hits are not "
                "ground)", "range": (0.0, 1.0), "strict_lower": False})
    car_fit_object_reach: float = field(default=0.5, metadata={
        "help": "car_fit takes as the car's points the object points within the refined box grown by this, m",
        "range": (0.0, 3.0), "strict_lower": False})
    car_fit_object_margin: float = field(default=0.1, metadata={
        "help": "car_fit costs one per car point more than this outside the moved footprint, m", "range": (0.0, 1.0),
        "strict_lower": False})

    def __post_init__(self):
        _params.validate(self)
        if self.views not in (1, 2, 4):
            raise ParameterError(f"RefineInferenceParams.views = {self.views!r}: must be 1, 2 or 4")

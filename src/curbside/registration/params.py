"""The registration stage's parameters, light to import: no NumPy, no SciPy.

The CLI builds ``curbside register``'s options from this dataclass alone, so ``curbside --help``
does not load the registration stage (it cost 1.8 s of the help); :mod:`.core` re-exports it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .. import params as _params
from ..errors import ParameterError


# (lower, upper) field pairs whose lower bound must sit below the upper one
_ORDERED_PAIRS = (("pole_radius_min", "pole_radius_max"), ("pole_ground_inner", "pole_ground_outer"),
                  ("pole_band_low", "pole_band_high"))


@dataclass(frozen=True)
class RegistrationParams:
    """Marking corners to GNSS, RANSAC + ICP, drift fitted in time (seed paper 002, section 3.5)."""

    seed: int = field(default=0, metadata={"help": "seed of the RANSAC draw and the subsamples", "range": (0, None), "strict_lower": False})
    coarse_tolerance: float = field(default=0.15, metadata={"help": "plan distance within which a control point lies on a corner in the coarse fit, m", "range": (0, 5.0)})
    coarse_tolerance_z: float = field(default=1.0, metadata={"help": "height disagreement allowed in the coarse fit (vertical drift), m", "range": (0, 10.0)})
    ransac_iterations: int = field(default=2000, metadata={"help": "control-point pairs drawn at most by the coarse RANSAC", "range": (1, 10_000_000)})
    icp_distance: float = field(default=0.6, metadata={"help": "correspondence distance of the corner-to-control-point ICP, m", "range": (0, 10.0)})
    far_distance: float = field(default=0.5, metadata={"help": "median plan residual after the coarse fit above which the control points are called off-site (wrong CRS), m", "range": (0, 100.0)})
    min_matched_share: float = field(default=0.5, metadata={"help": "least share of the control points given that the rigid fit must pair with a marking corner or post foot, else the match is refused as likely in the wrong place (0: off). Chosen on dev walks 1, 2, 12, 21, 61, 64, 906-925: those matched in the right place paired 0.58-1.0 of theirs (912: 34 of 58, 919: 10 of 17, 922: 21 of 36), walk 921 4 of 11 at a place 5.3 m off; on fresh walks 926-935, scored once, the 9 not refused as a repeating pattern paired 0.56-1.0 (934: 18 of 32) and none was refused by it", "range": (0, 1.0), "strict_lower": False})
    min_inside_share: float = field(default=0.8, metadata={"help": "least share of the control points given that the rigid fit must put inside the scan's plan footprint (they were measured on what the phone walked past), else the match is refused as likely in the wrong place (0: off). Chosen on the same dev walks: every one matched in the right place put all its control points inside, walk 921 7 of 11; so did all 9 fresh walks 926-935 that registered", "range": (0, 1.0), "strict_lower": False})
    gnss_sigma_xy: float = field(default=0.015, metadata={"help": "horizontal error of the control points (1 sigma), m (0.0227, the GNSS error and the extracted corners' 0.017 m RMS together, was worse on simulated seeds 1, 2, 21: RMSE 3D 0.0189 / 0.0131 / 0.0380 -> 0.0200 / 0.0154 / 0.0456 m)", "range": (0, 1.0)})
    gnss_sigma_z: float = field(default=0.02, metadata={"help": "vertical error of the control points (1 sigma), m", "range": (0, 1.0)})
    corner_sigma_along: float = field(default=0.0, metadata={"help": "extra error of an extracted corner along its marking (the dash end; across it the edge is sharp), added to the GNSS error there (1 sigma), m; 0 (default): isotropic (simulated seeds 1, 2, 21, RMSE 3D: 0 -> 0.0189 / 0.0131 / 0.0380 m, 0.02 -> 0.0193 / 0.0149 / 0.0400 m, 0.04 worse still on 1 and 2)", "range": (0, 1.0), "strict_lower": False})
    corner_radius: float = field(default=0.1, metadata={"help": "plan radius of the points that give a corner its height and time, m", "range": (0, 1.0)})
    pole_feet: bool = field(default=True, metadata={"help": "also pair control points with the feet of thin posts (sign and lamp posts) found in the scan's geometry, beside the marking corners (needs gps_time); --no-pole-feet: marking corners only (seeds 906-915, scored once in session 18, simulated before lamp-post control points were moved onto the post: RMSE 3D mean 0.0417 -> 0.0411 m, one seed of ten changed, 911: 0.0300 -> 0.0244; not re-measured on walks simulated since)"})
    pole_cell: float = field(default=0.1, metadata={"help": "plan cell of the post finder's vertical-extent test, m", "range": (0, 5.0)})
    pole_window: float = field(default=4.0, metadata={"help": "time window of the vertical-extent test (one pass, so the passes' vertical drift does not make the ground look vertical), s", "range": (0, 3600.0)})
    pole_min_height: float = field(default=0.2, metadata={"help": "least height a cell's points of one window span to count as vertical, m", "range": (0, 10.0)})
    pole_cell_points: int = field(default=5, metadata={"help": "fewest points of one window in a vertical cell", "range": (1, 1_000_000)})
    pole_max_width: float = field(default=0.35, metadata={"help": "widest plan extent of a post's vertical cells; points within half of it are the post's, m", "range": (0, 10.0)})
    pole_isolation: float = field(default=0.5, metadata={"help": "a post has no other vertical cell within this plan distance (walls, cars, hedges, fences), m", "range": (0, 10.0), "strict_lower": False})
    pole_ring: float = field(default=0.5, metadata={"help": "the ground ring about a post reaches this far beyond its width, m", "range": (0, 10.0)})
    pole_ring_points: int = field(default=10, metadata={"help": "fewest points of the ground ring in the pass a post is taken from", "range": (1, 1_000_000)})
    pole_min_points: int = field(default=20, metadata={"help": "fewest points of a post in the pass it is taken from", "range": (3, 1_000_000)})
    pole_band_low: float = field(default=0.05, metadata={"help": "a post's points start this far above the ground ring's lower half, m (the foot's grass and kerb below it are not the post)", "range": (0, 10.0), "strict_lower": False})
    pole_band_high: float = field(default=2.0, metadata={"help": "and end this far above it (a sign's plate and a lamp's arm above it are not the post), m", "range": (0, 100.0)})
    pole_radius_min: float = field(default=0.015, metadata={"help": "smallest fitted post radius kept (smaller: noise), m", "range": (0, 10.0)})
    pole_radius_max: float = field(default=0.2, metadata={"help": "largest fitted post radius kept (larger: a wall corner, a trunk), m", "range": (0, 10.0)})
    pole_ground_inner: float = field(default=0.03, metadata={"help": "the foot's height is the median ground from this far outside the fitted post, m", "range": (0, 10.0), "strict_lower": False})
    pole_ground_outer: float = field(default=0.25, metadata={"help": "to this far outside it (a kerb half a metre off is not the foot's ground), m", "range": (0, 10.0)})
    pole_ground_slack: float = field(default=0.03, metadata={"help": "the foot's ground points lie at most this far above the post's lowest point kept (higher: the post's own lowest hits), m", "range": (0, 10.0), "strict_lower": False})
    pole_ground_points: int = field(default=5, metadata={"help": "fewest ground points about a post that give its foot a height", "range": (1, 1_000_000)})
    drift: bool = field(default=True, metadata={"help": "fit the IMU drift in time (needs gps_time); --no-drift: one rigid transform"})
    knot_spacing: float = field(default=2.0, metadata={"help": "seconds between the knots of the drift correction", "range": (0, 3600.0)})
    smoothness: float = field(default=0.003, metadata={"help": "expected second difference of the drift between knots (1 sigma), m", "range": (0, 10.0)})
    smoothness_xy: float = field(default=0.0001, metadata={"help": "expected second difference of the plan and heading drift between knots (1 sigma; heading in m at 10 m), m (tuned on simulated seeds 1, 2, 21 with --plan-drift: 0.0005 / 0.00025 / 0.0001 / 0.00005 gave a mean RMSE 3D of 0.0312 / 0.0268 / 0.0233 / 0.0238 m: a dozen control points at half as many times hold only a stiff plan drift)", "range": (0, 10.0)})
    smoothness_xy_choices: str = field(default="", metadata={"help": "with --plan-drift: other plan smoothness values (comma-separated, m) tried after the fit; the one whose leave-one-time-out plan error on the scan's own control points is smallest wins (no truth involved); empty (default): --smoothness-xy as given (0.00003,0.0003,0.001 on simulated seeds 41, 42, 43, 45 gave RMSE 3D 0.0421 / 0.0240 / 0.0276 / 0.0282 m against 0.0421 / 0.0205 / 0.0277 / 0.0304: 4-6 time groups choose too noisily)"})
    min_pass_gap: float = field(default=5.0, metadata={"help": "points seen this many seconds apart count as different passes, s", "range": (0, 3600.0)})
    overlap_radius: float = field(default=0.1, metadata={"help": "pairing radius of points of different passes, m", "range": (0, 1.0)})
    overlap_sigma: float = field(default=0.01, metadata={"help": "point-to-plane error of an overlap pair (1 sigma), m (0.02 / 0.04 on simulated seeds 1, 2, 21: RMSE 3D 0.0189 / 0.0131 / 0.0380 -> 0.0182 / 0.0144 / 0.0366 and 0.0178 / 0.0141 / 0.0380 m, means 0.0233 -> 0.0230 / 0.0233: no clear gain)", "range": (0, 1.0)})
    fit_points: int = field(default=300_000, metadata={"help": "points subsampled for the drift fit", "range": (1000, 100_000_000)})
    edge_share: float = field(default=0.5, metadata={"help": "share of the drift fit's points drawn where paint meets road (the plan evidence of the overlap); the rest uniform", "range": (0, 1.0), "strict_lower": False})
    drift_iterations: int = field(default=6, metadata={"help": "Gauss-Newton steps of the drift fit", "range": (1, 100)})
    robust_loss: str = field(default="huber", metadata={"help": "robust weights of the overlap between passes: huber (IRLS, scale from the residuals' MAD; a pass still far off keeps a bounded pull) or tukey (cut-off shrinking from 0.6 to 0.04 m; drops such a pass)"})
    huber_k: float = field(default=1.345, metadata={"help": "Huber threshold in robust scales (1.4826 x median |residual|)", "range": (0, 100.0)})
    colour_lift: float = field(default=0.1, metadata={"help": "relief given to lightness (0..1) when pairing passes, so paint and kerb edges hold them together in plan, m (0: geometry only; 0.2 on simulated seeds 1, 2, 21: RMSE 3D 0.0189 / 0.0131 / 0.0380 -> 0.0222 / 0.0152 / 0.0346 m, mean 0.0233 -> 0.0240)", "range": (0, 1.0), "strict_lower": False})
    max_flatness: float = field(default=0.05, metadata={"help": "overlap pairs need a target neighbourhood this planar (smallest / middle eigenvalue)", "range": (0, 1.0)})
    plan_drift: bool = field(default=True, metadata={"help": "also fit plan drift (dx, dy, heading) in time, to the control points and the paint edges and kerbs where passes overlap; --no-plan-drift: heights are fitted in time, plan stays rigid (simulated seeds 1, 2, 21, RMSE 3D of every point: rigid plan 0.0357 / 0.0227 / 0.0606 m, plan drift 0.0189 / 0.0131 / 0.0380 m with the edge-weighted subsample and --smoothness-xy 0.0001)"})
    control_huber_k: float = field(default=0.0, metadata={"help": "with --drift: Huber threshold of the control points in GNSS sigmas of their plan residual (a corner on worn paint, or blurred where passes disagree, pulls with a bounded force); 0 (default): least squares (2 on simulated seeds 41, 42, 43, 45: RMSE 3D 0.0421 / 0.0205 / 0.0277 / 0.0304 -> 0.0375 / 0.0212 / 0.0290 / 0.0300 m; tuning seeds 1, 2, 21: 0.0189 / 0.0131 / 0.0380 -> 0.0186 / 0.0138 / 0.0424 m)", "range": (0, 100.0), "strict_lower": False})
    corner_pass_mean: bool = field(default=False, metadata={"help": "with --plan-drift: a corner's plan position is predicted as the mean over the passes that saw it, weighted by their points (the marking raster it came from merges every pass); default: at the time of the pass with most points (simulated seed 41, the one with corners seen by two passes: plan error 4.17 -> 4.13 cm, no clear gain)"})
    plan_span_points: int = field(default=0, metadata={"help": "with --no-plan-drift: plan drift (dx, dy, heading) piecewise linear on coarse knots, each span holding this many matched control points (fewer than one span: plan rigid), the overlap then fitting heights only; 0 (default): plan rigid (on simulated seeds 1-2, 9-11 control points, 4 and 8 did not beat the rigid plan: 0.044 -> 0.047 and 0.045 m, measured before the pairing fixes)", "range": (0, 10_000), "strict_lower": False})
    plan_min_span: float = field(default=30.0, metadata={"help": "shortest span of the coarse plan drift knots, s", "range": (0, 3600.0)})
    national_sigma: float = field(default=0.05, metadata={"help": "height error of the national tile's ground (1 sigma) when one anchors the fit, m", "range": (0, 1.0)})
    prior_xy: float = field(default=0.1, metadata={"help": "with --plan-drift: 1-sigma prior of the plan drift about the rigid fit, m", "range": (0, 10.0)})
    unsupported_prior_xy: float = field(default=0.0, metadata={"help": "with --plan-drift: 1-sigma plan prior about the rigid fit on the stretches of the walk the fit's own evidence leaves without plan support (no control point within 5 s, no paint or kerb shared with another pass), applied after the fit and refined by two more steps, m; 0 (default): off (the plan there carries the nearest supported time's correction along). Off by default because it did not carry over to fresh seeds 916-925 (scored once, on and off in one job, tree 38b06b2 with 0.02 / 0.05 as the default): RMSE 3D 0.0281 / 0.0230 / 0.0251 / 0.0374 / 0.0232 / 0.1136 / 0.0234 / 0.0215 m with it, 0.0281 / 0.0211 / 0.0249 / 0.0350 / 0.0232 / 0.1136 / 0.0240 / 0.0208 without (seeds 916-920, 922, 923, 925; 921 matched in the wrong place either way, 924 refused), mean 0.0369 against 0.0364. 0.02 / 0.05 was chosen on dev seeds 913 and 914 (a global prior_xy 0.03 / prior_yaw_deg 0.1 helped them, 0.042 / 0.051 -> 0.033 / 0.034, but hurt 907, 908, 910, 915); 0.02 / 0.05 on the unsupported stretches only, RMSE 3D on dev seeds 906, 907, 908, 910, 911, 912, 913, 914, 915: 0.0724 / 0.0203 / 0.0098 / 0.0315 / 0.0244 / 0.0145 / 0.0421 / 0.0505 / 0.0202 -> 0.0707 / 0.0209 / 0.0096 / 0.0316 / 0.0242 / 0.0148 / 0.0327 / 0.0340 / 0.0227 m, mean 0.0317 -> 0.0290; older dev seeds 1, 2, 21, 64: 0.0211 / 0.0131 / 0.0380 / 0.0261 -> 0.0246 / 0.0131 / 0.0363 / 0.0259; the simulator's plan drift is at most 0.05 m and 0.3 degrees, a real phone's may be larger", "range": (0, 10.0), "strict_lower": False})
    unsupported_prior_yaw_deg: float = field(default=0.05, metadata={"help": "with --plan-drift and unsupported_prior_xy > 0: the heading prior there, degrees", "range": (0, 45.0)})
    prior_yaw_deg: float = field(default=0.3, metadata={"help": "with --plan-drift: 1-sigma prior of the heading drift about the rigid fit, degrees", "range": (0, 45.0)})

    def __post_init__(self):
        _params.validate(self)
        self.smoothness_xy_values()
        for low, high in _ORDERED_PAIRS:
            if getattr(self, low) >= getattr(self, high):
                raise ParameterError(f"--{low.replace('_', '-')} {getattr(self, low)} must be below --{high.replace('_', '-')} "
                                     f"{getattr(self, high)} (RegistrationParams.{low} < {high})")
        if self.robust_loss not in ("huber", "tukey"):
            raise ParameterError(f"RegistrationParams.robust_loss = {self.robust_loss!r}: must be huber or tukey")

    def smoothness_xy_values(self) -> tuple:
        """``smoothness_xy_choices`` as positive floats (empty: none)."""
        try:
            values = tuple(float(v) for v in self.smoothness_xy_choices.split(",") if v.strip())
        except ValueError:
            values = (-1.0,)
        if any(not (0 < v <= 10.0) for v in values):
            raise ParameterError(f"RegistrationParams.smoothness_xy_choices = {self.smoothness_xy_choices!r}: give "
                                 "comma-separated values in (0, 10] m, or an empty string")
        return values

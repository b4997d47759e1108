"""Settings of the learned detectors, declared once and stored with the weights.

A weights file records the curbside version, the model name, this configuration and the input
feature list; :func:`curbside.detection.learned.load` refuses a file whose record differs from what
this library would build.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ... import params as _params

#: class names in label order (index = label id)
CLASS_NAMES = ("Car", "Pedestrian")
#: mean (length, width, height) per class on the simulated UAV frames: the anchors of the size regression
CLASS_SIZES = ((4.4, 1.8, 1.55), (0.42, 0.42, 1.7))
#: per-point inputs the networks read, in this order (the frame's columns x y z reflectance)
POINT_FEATURES = ("x", "y", "z", "reflectance")
#: the yaw symmetry per class: a car box is the same box turned by pi, a pedestrian's square one turned by pi/2
YAW_PERIOD_FACTOR = (2, 4)


@dataclass(frozen=True)
class LearnedConfig:
    """Grid and network sizes of the learned UAV detectors (PV-RCNN / PointRCNN style, CPU sized).

    The default range (128 m x 102.4 m around the sensor) holds the 50 m radius that
    :mod:`curbside.evaluation.detection` scores: 45 degrees off nadir from 50 m, where the scan is dense
    enough to see a pedestrian."""

    x_min: float = field(default=-64.0, metadata={"help": "detection range along sensor x, lower end, m", "range": (-1000.0, 0.0)})
    x_max: float = field(default=64.0, metadata={"help": "detection range along sensor x, upper end, m", "range": (0.0, 1000.0)})
    y_min: float = field(default=-51.2, metadata={"help": "detection range along sensor y, lower end, m", "range": (-1000.0, 0.0)})
    y_max: float = field(default=51.2, metadata={"help": "detection range along sensor y, upper end, m", "range": (0.0, 1000.0)})
    pillar: float = field(default=0.4, metadata={"help": "BEV pillar (voxel column) size, m", "range": (0.05, 2.0)})
    ground_cell: float = field(default=3.2, metadata={"help": "cell of the coarse ground-height map, m", "range": (0.5, 20.0)})
    height_slices: int = field(default=6, metadata={"help": "voxel layers above the ground (0.5 m each) counted per pillar", "range": (1, 32)})
    proposals: int = field(default=64, metadata={"help": "BEV proposals kept per frame", "range": (1, 1000)})
    keypoints: int = field(default=384, metadata={"help": "keypoints sampled by FPS near the proposals", "range": (8, 8192)})
    grid_size: int = field(default=6, metadata={"help": "RoI grid points per side (PV-RCNN: 6)", "range": (2, 12)})
    score_threshold: float = field(default=0.05, metadata={"help": "smallest proposal score kept at inference", "range": (0.0, 1.0), "strict_lower": False})
    nms_iou: float = field(default=0.1, metadata={"help": "3D IoU above which the lower-scored box is dropped", "range": (0.0, 1.0)})

    def __post_init__(self):
        _params.validate(self)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(rows along y, columns along x) of the pillar grid.

        Returns
        -------
        tuple of int
            (rows, columns).
        """
        return (round((self.y_max - self.y_min) / self.pillar), round((self.x_max - self.x_min) / self.pillar))

    def as_dict(self) -> dict:
        """The configuration as a plain dict (stored with the weights).

        Returns
        -------
        dict
            Field name -> value.
        """
        return asdict(self)


@dataclass(frozen=True)
class RefineConfig:
    """Settings of the cluster-proposal + canonical-refinement detector (``pointrcnn``), stored with its weights.

    Stage one is training-free (the baseline's clusters with looser rules, :data:`.pointrcnn.PROPOSAL_PARAMS`);
    these fields size stage two, the learned canonical point refinement."""

    pool_points: int = field(default=64, metadata={"help": "points pooled per proposal (sampled, object points first)", "range": (8, 4096)})
    car_enlarge: float = field(default=1.2, metadata={"help": "a car proposal's box grows by this on each side before its points are pooled, m", "range": (0.0, 5.0), "strict_lower": False})
    ped_enlarge: float = field(default=0.5, metadata={"help": "... a pedestrian proposal's, m", "range": (0.0, 5.0), "strict_lower": False})
    crop_below: float = field(default=0.3, metadata={"help": "pooled points reach this far below the ground map, m", "range": (0.0, 5.0), "strict_lower": False})
    crop_above: float = field(default=3.5, metadata={"help": "... and this far above it, m", "range": (0.5, 20.0)})
    point_channels: tuple = field(default=(32, 64, 128), metadata={"help": "widths of the shared point MLP"})
    head_channels: tuple = field(default=(128, 96), metadata={"help": "widths of the MLP after pooling"})
    score_threshold: float = field(default=0.01, metadata={"help": "smallest refined score kept", "range": (0.0, 1.0), "strict_lower": False})
    nms_iou: float = field(default=0.1, metadata={"help": "3D IoU above which the lower-scored refined box is dropped", "range": (0.0, 1.0)})

    def __post_init__(self):
        _params.validate(self)

    def as_dict(self) -> dict:
        """The configuration as a plain dict (stored with the weights).

        Returns
        -------
        dict
            Field name -> value.
        """
        return asdict(self)


"""The detectors by name: the training-free baseline and the learned PV-RCNN- and PointRCNN-style
networks. Kept apart from :mod:`curbside.detection.base` (the interface every detector imports), so
the interface never imports its implementations back."""
from __future__ import annotations

from ..errors import ParameterError
from .base import Detector


def get_detector(name: str, weights=None, **options) -> Detector:
    """The detector called ``name``: 'baseline' (training-free), 'pvrcnn' or 'pointrcnn' (learned, packaged weights
    unless ``weights`` names a file).

    Parameters
    ----------
    name : str
        'baseline', 'pvrcnn' or 'pointrcnn' (anything else is a one-line ParameterError).
    weights : str or pathlib.Path, optional
        A learned model's weights file; the packaged ones where None (the baseline takes none).
    **options
        The baseline's :class:`~curbside.detection.baseline.BaselineParams` fields, or the learned models'
        ``threads`` and pointrcnn's inference options (``views``, ``ped_footprint``).

    Returns
    -------
    Detector
        The detector.
    """
    if name == "baseline":
        from .baseline import BaselineDetector, BaselineParams

        if weights is not None:
            raise ParameterError("the baseline detector is training-free: it takes no weights file")
        return BaselineDetector(BaselineParams(**options))
    if name in ("pvrcnn", "pointrcnn"):
        try:
            from . import learned
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("curbside.detection.learned"):
                raise ParameterError(f"model {name!r} is not available in this installation "
                                     "(no module curbside.detection.learned); use --model baseline") from None
            raise
        return learned.load_detector(name, weights, **options)
    raise ParameterError(f"unknown model name {name!r}; choose baseline, pvrcnn or pointrcnn")

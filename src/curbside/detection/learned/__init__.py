"""Learned 3D detectors for UAV LiDAR frames, in PyTorch on a CPU (seed paper 003).

* ``pvrcnn``: two-stage point-voxel detector after PV-RCNN (:mod:`.pvrcnn`);
* ``pointrcnn``: PointRCNN's canonical point refinement over training-free cluster proposals
  (:mod:`.pointrcnn`; stage one is the baseline's clustering, not learned).

    from curbside.detection.learned import train_detector, load
    train_detector("/data/uav/train", "pvrcnn.pt", model="pvrcnn", steps=6000, augment=True, seed=0)
    train_detector(["/data/a", "/data/b"], "pointrcnn.pt", model="pointrcnn", epochs=16)
    dets = load("pvrcnn").predict(points)        # packaged weights, or a path to a .pt file

A weights file records the curbside version, the model, its configuration, the point features
and the classes; :func:`load` refuses a file made by another version or for another layout with a
one-line :class:`~curbside.errors.ModelError`.
"""
from __future__ import annotations

import logging
from importlib import resources
from pathlib import Path

import numpy as np

from ... import __version__
from ...errors import ModelError, ParameterError
from ..base import Detections, Detector
from .config import CLASS_NAMES, POINT_FEATURES, LearnedConfig, RefineConfig

logger = logging.getLogger(__name__)

MODEL_NAMES = ("pvrcnn", "pointrcnn")
FILE_FORMAT = "curbside-learned-detector/1"
#: the configuration class each model's weights record
CONFIGS = {"pvrcnn": LearnedConfig, "pointrcnn": RefineConfig}
#: torch threads while a learned detector predicts, unless told otherwise: one is faster than two for these small
#: per-crop networks (session 18, ``benchmarks/learned_detector_bench.py --threads 1,2 --rounds 3 --only
#: baseline,pointrcnn``, 20 test frames, 2-core machine at load 12-13: pointrcnn 82.1 CPU-ms / 343 ms wall a
#: frame on one thread, 242.5 / 981 on two; session 17 saw the same at load 5: 46.5 / 119 against 169 / 440)
INFERENCE_THREADS = 1


def build(name: str, cfg=None):
    """A fresh (untrained) network ``name``.

    Parameters
    ----------
    name : str
        'pvrcnn' or 'pointrcnn' (anything else is a one-line ParameterError).
    cfg : LearnedConfig or RefineConfig, optional
        The network's configuration; its defaults where None.

    Returns
    -------
    torch.nn.Module
        The network (PVRCNN or PointRCNN).
    """
    if name == "pvrcnn":
        from .pvrcnn import PVRCNN

        return PVRCNN(cfg)
    if name == "pointrcnn":
        from .pointrcnn import PointRCNN

        return PointRCNN(cfg)
    raise ParameterError(f"unknown model name {name!r}; choose {' or '.join(MODEL_NAMES)}")


def _loss_fn(name: str):
    """The window losses of the end-to-end trained 'pvrcnn' (:func:`.train.fit`)."""
    if name != "pvrcnn":
        raise ParameterError(f"{name!r} trains on precomputed crops (:mod:`.pointrcnn_train`), not on windows")
    from .pvrcnn import pvrcnn_losses

    return pvrcnn_losses


class LearnedDetector(Detector):
    """A trained network behind the :class:`~curbside.detection.base.Detector` interface."""

    def __init__(self, network, record: dict | None = None, threads: int | None = None):
        self.network = network.eval()
        self.name = network.name
        self.record = record or {}
        self.threads = threads or INFERENCE_THREADS

    def _predict(self, points: np.ndarray) -> Detections:
        import torch

        torch.set_num_threads(self.threads)
        boxes, scores, labels = self.network.detect(torch.as_tensor(points, dtype=torch.float32))
        return Detections(boxes.double().numpy(), scores.double().numpy(), np.array(CLASS_NAMES)[labels.numpy()])


def save(network, path, training: dict | None = None) -> Path:
    """Write ``network``'s weights with the record :func:`load` checks (atomic).

    Parameters
    ----------
    network : torch.nn.Module
        A network of :func:`build`.
    path : str or pathlib.Path
        The ``.pt`` file written.
    training : dict, optional
        How it was trained (kept in the record's ``training``).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import torch

    from ...io.registry import atomic_output

    record = {
        "format": FILE_FORMAT, "curbside_version": __version__, "model": network.name,
        "config": network.cfg.as_dict(), "point_features": list(POINT_FEATURES), "classes": list(CLASS_NAMES),
        "training": dict(training or {}),
        "state_dict": {k: v.detach().clone() for k, v in network.state_dict().items()},
    }
    with atomic_output(path) as tmp:
        torch.save(record, tmp)
    return Path(path)


def packaged_weights(name: str) -> Path:
    """Path of the weights shipped in ``curbside/detection/models/<name>.pt``.

    Parameters
    ----------
    name : str
        The model name ('pvrcnn' or 'pointrcnn').

    Returns
    -------
    pathlib.Path
        The file's path (it may not exist).
    """
    return Path(str(resources.files("curbside.detection").joinpath("models", f"{name}.pt")))


def _check_record(record, path) -> None:
    if not isinstance(record, dict) or record.get("format") != FILE_FORMAT:
        raise ModelError(f"{path}: not a curbside learned-detector weights file")
    if record.get("curbside_version") != __version__:
        raise ModelError(f"{path}: weights from curbside {record.get('curbside_version')}, this is {__version__}; "
                         f"retrain with 'curbside detect train' or use weights of this version")
    if record.get("model") not in MODEL_NAMES:
        raise ModelError(f"{path}: unknown model {record.get('model')!r} in the weights file")
    if list(record.get("point_features", [])) != list(POINT_FEATURES) or list(record.get("classes", [])) != list(CLASS_NAMES):
        raise ModelError(f"{path}: weights read features {record.get('point_features')} / classes {record.get('classes')}, "
                         f"this library gives {list(POINT_FEATURES)} / {list(CLASS_NAMES)}; retrain them")
    known = set(CONFIGS[record["model"]]().as_dict())
    if set(record.get("config", {})) != known:
        raise ModelError(f"{path}: the weights' configuration has fields {sorted(record.get('config', {}))}, "
                         f"this library's has {sorted(known)}; retrain them")


def load(name_or_path, threads: int | None = None) -> LearnedDetector:
    """A :class:`LearnedDetector` from packaged weights (``'pvrcnn'``, ``'pointrcnn'``) or a ``.pt`` path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A model name (its packaged weights) or a weights file.
    threads : int, optional
        Torch threads while it predicts; :data:`INFERENCE_THREADS` (1) where None.

    Returns
    -------
    LearnedDetector
        The network with the weights loaded, in eval mode. A missing, foreign or corrupt file, weights of
        another curbside version, features or configuration are a one-line ModelError.
    """
    import torch

    path = packaged_weights(name_or_path) if name_or_path in MODEL_NAMES else Path(name_or_path)
    if not path.is_file():
        where = "no packaged weights" if name_or_path in MODEL_NAMES else "no such weights file"
        raise ModelError(f"{path}: {where}; train them with 'curbside detect train'")
    try:
        record = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several kinds for a corrupt or foreign file
        raise ModelError(f"{path}: cannot read the weights file ({type(exc).__name__}); it is not a torch file of curbside") from None
    _check_record(record, path)
    config = CONFIGS[record["model"]](**{k: (tuple(v) if isinstance(v, list) else v) for k, v in record["config"].items()})
    network = build(record["model"], config)
    try:
        network.load_state_dict(record["state_dict"])
    except RuntimeError as exc:
        raise ModelError(f"{path}: the weights do not fit the {record['model']} network of this library "
                         f"({str(exc).splitlines()[0]})") from None
    return LearnedDetector(network, record, threads)


def load_detector(name: str, weights=None, threads: int | None = None, **options) -> LearnedDetector:
    """Entry point of :func:`curbside.detection.get_detector`: model ``name`` from ``weights`` (or packaged).

    ``options`` are the fields of :class:`~curbside.detection.refine_params.RefineInferenceParams` for
    'pointrcnn' (e.g. ``views=1``); 'pvrcnn' takes none.

    Parameters
    ----------
    name : str
        'pvrcnn' or 'pointrcnn'.
    weights : str or pathlib.Path, optional
        A weights file; the packaged weights where None.
    threads : int, optional
        Torch threads while it predicts; :data:`INFERENCE_THREADS` (1) where None.
    **options
        Inference options of 'pointrcnn' (``views``, ``ped_footprint``).

    Returns
    -------
    LearnedDetector
        The detector; weights of another model or an unknown option are a one-line error.
    """
    from ..refine_params import RefineInferenceParams

    inference = _inference_params(name, options, RefineInferenceParams)
    det = load(name if weights is None else weights, threads)
    if det.name != name:
        raise ModelError(f"{weights}: holds {det.name} weights, not {name}")
    if inference is not None:
        det.network.inference = inference
    return det


def _inference_params(name: str, options: dict, cls):
    """``cls(**options)`` for 'pointrcnn' (None without options), with a one-line error for an unknown option."""
    import dataclasses

    if not options:
        return None
    known = {f.name for f in dataclasses.fields(cls)}
    if name != "pointrcnn" or set(options) - known:
        takes = f"takes only {sorted(known)}" if name == "pointrcnn" else "takes no options"
        raise ParameterError(f"the {name} detector {takes}, not {sorted(set(options) - known) or sorted(options)}")
    return cls(**options)


def _dataset_list(dataset_dir) -> list:
    return [dataset_dir] if isinstance(dataset_dir, (str, Path)) else list(dataset_dir)


def _initial_network(model: str, config, init):
    """(network, record of where it started or None): fresh, or the weights of ``init`` to go on training."""
    if init is None:
        return build(model, config), None
    if model != "pointrcnn":
        raise ParameterError(f"--init goes on training pointrcnn weights; {model} trains from scratch only")
    if config is not None:
        raise ParameterError("init weights bring their own configuration; give init or config, not both")
    start = load_detector(model, init)
    # the start's own record, its folder list included: that every run of the chain kept off the test seeds is
    # checked over the whole chain (tests/detection/learned/test_pointrcnn.py)
    return start.network.train(), {"weights": str(init), "training": dict(start.record.get("training") or {})}


def train_detector(dataset_dir, out_path, model: str = "pointrcnn", steps: int = 6000, augment: bool = True, seed: int = 0,
          threads: int = 1, config=None, limit: int | None = None, epochs: int | None = None,
          progress: bool = False, init=None, lr: float | None = None) -> Path:
    """Train ``model`` on the frames under ``dataset_dir`` and write its weights to ``out_path``.

    (Not called ``train``: importing the submodule :mod:`.train` would replace a package attribute of that name.)

    Parameters
    ----------
    dataset_dir : folder, or list of folders, of ``curbside simulate uav`` outputs (velodyne/*.bin + boxes/*.txt)
    out_path : the weights file to write (``.pt``)
    model : 'pvrcnn' or 'pointrcnn'
    steps : optimiser steps of 'pvrcnn' (:class:`.train.TrainParams`)
    augment, seed, threads : see :class:`.train.TrainParams` / :class:`.pointrcnn_train.RefineTrainParams`
    config : :class:`LearnedConfig` ('pvrcnn') or :class:`RefineConfig` ('pointrcnn'); default when None
    limit : use only the first ``limit`` frames of each folder (quick runs)
    epochs : passes over the crops of 'pointrcnn' (default :class:`.pointrcnn_train.RefineTrainParams`)
    progress : show a progress bar while the crops are cut ('pointrcnn')
    init : a weights file of ``model`` to go on training from (a new learning-rate cycle; 'pointrcnn' only);
        its configuration is kept and ``config`` must be None
    lr : peak learning rate ('pointrcnn'; default :class:`.pointrcnn_train.RefineTrainParams`)

    Returns
    -------
    Path of the weights written.
    """
    import time

    import torch

    if model not in MODEL_NAMES:
        raise ParameterError(f"unknown model name {model!r}; choose {' or '.join(MODEL_NAMES)}")
    dirs = _dataset_list(dataset_dir)
    torch.manual_seed(seed)
    network, start = _initial_network(model, config, init)
    t0 = time.time()
    if model == "pointrcnn":
        from .data import frame_files
        from .pointrcnn_train import RefineTrainParams, build_crops, fit_refinement

        tp = RefineTrainParams(augment=augment, seed=seed, threads=threads,
                               **({} if epochs is None else {"epochs": epochs}), **({} if lr is None else {"lr": lr}))
        pairs = [pair for d in dirs for pair in frame_files(d)[:limit]]
        crops = build_crops(network, pairs, tp, progress)
        history = fit_refinement(network, crops, tp)
        extra = {"frames": len(pairs), "crops": len(crops), "epochs": tp.epochs, "batch": tp.batch, "lr": tp.lr,
                 "augmented_copies": tp.augmented_copies if augment else 0}
    else:
        from .data import load_frames
        from .train import TrainParams, fit

        tp = TrainParams(steps=steps, augment=augment, seed=seed, threads=threads)
        frames = load_frames(dirs, network.cfg, limit)
        history = fit(network, frames, tp, _loss_fn(model))
        extra = {"frames": len(frames), "steps": steps}
    if start is not None:
        extra["init"] = start
    training = {"dataset": [str(d) for d in dirs], "limit": limit, "augment": augment, "seed": seed, **extra,
                "seconds": round(time.time() - t0, 1), "final_loss": float(np.mean(history[-100:])) if history else None}
    return save(network, out_path, training)

"""Learned detectors: forward passes, losses, detections, weights round trip and refusal of foreign weights
(the pointrcnn detector's own tests: test_pointrcnn.py)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from curbside.detection import get_detector
from curbside.detection.learned import build, load, save
from curbside.detection.learned.bev import full_grid
from curbside.detection.learned.config import LearnedConfig
from curbside.errors import DataError, ModelError, ParameterError

SMALL = LearnedConfig(x_min=-12.8, x_max=12.8, y_min=-12.8, y_max=12.8, keypoints=64, proposals=8)
CAR = [3.0, 2.0, -49.25, 4.4, 1.8, 1.5, 0.4]
PEDESTRIAN = [-4.0, -3.0, -49.15, 0.45, 0.45, 1.7, 0.0]


def scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A flat street at z = -50 with one car and one pedestrian, points on their tops and sides."""
    rng = np.random.default_rng(seed)
    ground = np.column_stack([rng.uniform(-12.8, 12.8, (3000, 2)), rng.normal(-50.0, 0.02, 3000)])
    parts = [ground]
    for box, n in ((CAR, 300), (PEDESTRIAN, 40)):
        x, y, z, length, width, height, yaw = box
        local = rng.uniform(-0.5, 0.5, (n, 3)) * [length, width, height]
        local[: n // 2, 2] = height / 2  # the roof / head seen from above
        c, s = np.cos(yaw), np.sin(yaw)
        parts.append(np.column_stack([x + c * local[:, 0] - s * local[:, 1], y + s * local[:, 0] + c * local[:, 1], z + local[:, 2]]))
    xyz = np.vstack(parts)
    points = np.column_stack([xyz, rng.uniform(0, 1, len(xyz))]).astype(np.float32)
    return points, np.array([CAR, PEDESTRIAN]), np.array([0, 1])


@pytest.mark.parametrize("name", ["pvrcnn"])
def test_training_losses_are_finite_and_backpropagate(name):
    from curbside.detection.learned import _loss_fn

    torch.manual_seed(0)
    model = build(name, SMALL).train()
    points, boxes, labels = scene()
    losses = _loss_fn(name)(model, torch.as_tensor(points), torch.tensor(boxes, dtype=torch.float32),
                            torch.as_tensor(labels), full_grid(SMALL), torch.Generator().manual_seed(0))
    assert {"box", "confidence", "refine"} <= set(losses)
    total = sum(losses.values())
    assert torch.isfinite(total)
    total.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert len(grads) > 10 and all(torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("name", ["pvrcnn", "pointrcnn"])
def test_detections_have_the_interface_shapes_and_survive_a_round_trip(name, tmp_path):
    from curbside.detection.learned import CONFIGS

    torch.manual_seed(0)
    model = build(name, SMALL if name == "pvrcnn" else CONFIGS[name]()).eval()
    points, _, _ = scene()
    path = save(model, tmp_path / f"{name}.pt", {"note": "untrained"})
    det = get_detector(name, weights=path)
    a, b = det.predict(points), load(path).predict(points)
    assert a.boxes.shape[1] == 7 and len(a.scores) == len(a.labels) == len(a.boxes)
    assert set(a.labels.tolist()) <= {"Car", "Pedestrian"}
    assert np.all((a.scores >= 0) & (a.scores <= 1))
    np.testing.assert_allclose(a.boxes, b.boxes)
    np.testing.assert_allclose(a.scores, b.scores)
    assert det.record["training"] == {"note": "untrained"}


def test_weights_of_another_version_or_model_are_refused(tmp_path):
    model = build("pvrcnn", SMALL)
    path = save(model, tmp_path / "w.pt")
    record = torch.load(path, weights_only=True)
    record["curbside_version"] = "0.0.1"
    torch.save(record, tmp_path / "old.pt")
    with pytest.raises(ModelError, match="curbside 0.0.1"):
        load(tmp_path / "old.pt")
    with pytest.raises(ModelError, match="holds pvrcnn weights"):
        get_detector("pointrcnn", weights=path)
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ModelError, match="cannot read"):
        load(tmp_path / "junk.pt")
    with pytest.raises(ModelError, match="no such weights file"):
        load(tmp_path / "missing.pt")


def test_bad_input_is_a_clear_error():
    det = load_untrained()
    with pytest.raises(DataError, match="empty frame"):
        det.predict(np.zeros((0, 4)))
    with pytest.raises(ParameterError, match="unknown model"):
        build("votenet")


def load_untrained():
    from curbside.detection.learned import LearnedDetector

    return LearnedDetector(build("pvrcnn", SMALL))


def test_batchnorm_statistics_are_re_estimated_on_whole_frames():
    from curbside.detection.learned.data import Frame
    from curbside.detection.learned.train import recalibrate_batchnorm

    model = build("pvrcnn", SMALL)
    points, boxes, labels = scene()
    frames = [Frame("a", points, boxes, labels), Frame("b", scene(1)[0], boxes, labels)]
    bn = model.stage1.encoder.mlp[1]
    assert torch.all(bn.running_mean == 0)
    assert recalibrate_batchnorm(model, frames, count=2) == 2
    assert not model.training and int(bn.num_batches_tracked) == 2
    assert bn.momentum == 0.1 and torch.all(bn.running_var > 0) and bool(bn.running_mean.abs().sum() > 0)
    assert recalibrate_batchnorm(build("pointrcnn"), frames) == 0  # no BatchNorm there

"""pointrcnn's test-time views: a mirrored or turned crop is the crop of the mirrored scene or turned
proposal, residuals are written back against the proposal, and ``views`` averages them."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from curbside.cli.evaluate_detection import parse_spec
from curbside.cli.main import main
from curbside.detection.learned import load, load_detector
from curbside.detection.learned.pointrcnn import crop_inputs, unview_residuals, view_crops
from curbside.detection.learned.targets import decode_residuals
from curbside.detection.refine_params import RefineInferenceParams
from curbside.errors import ParameterError

from ..scenes import frame, write_frames


def _mirror(boxes):
    out = np.array(boxes, dtype=np.float64, copy=True)
    out[:, 1] *= -1
    out[:, 6] *= -1
    return out


def _scene():
    """A frame of the synthetic scene with its proposals: the truth car and pedestrian, shifted and turned a little."""
    points, boxes, _ = frame(0)
    rois = boxes[:2] + [[0.4, -0.3, 0.05, 0.3, -0.1, 0.1, 0.12], [0.2, 0.1, 0, 0, 0, 0, 0.3]]
    return points, np.full(len(points), -50.0), rois, np.array([0, 1]), np.array([0.8, 0.6])


def _pooled(feats, k):
    return np.unique(np.round(feats[k], 4), axis=0)  # the pooled set of points, not their order


@pytest.mark.parametrize("turned,mirrored", [(False, True), (True, False), (True, True)])
def test_a_view_of_a_crop_is_the_crop_of_the_turned_proposal_or_mirrored_scene(turned, mirrored):
    points, ground, rois, labels, scores = _scene()
    cfg = load("pointrcnn").network.cfg
    feats, glob = view_crops(*crop_inputs(points, ground, rois, labels, scores, cfg), turned, mirrored)
    assert (feats[..., 6] > 0.5).any(axis=1).all()  # both crops hold object points (height / 2 above 1 m)
    other_rois = rois + [0, 0, 0, 0, 0, 0, math.pi] if turned else rois.copy()
    other_points = points.copy()
    if mirrored:
        other_points[:, 1] *= -1
        other_rois = _mirror(other_rois)
    feats2, glob2 = crop_inputs(other_points, ground, other_rois, labels, scores, cfg)
    np.testing.assert_allclose(glob, glob2, atol=1e-5)
    for k in range(len(rois)):
        np.testing.assert_allclose(_pooled(feats, k), _pooled(feats2, k), atol=2e-3)
    assert not np.allclose(glob[:, 7:9], crop_inputs(points, ground, rois, labels, scores, cfg)[1][:, 7:9])


@pytest.mark.parametrize("turned,mirrored", [(False, True), (True, False), (True, True)])
def test_residuals_of_a_view_written_back_give_the_same_box(turned, mirrored):
    rois = torch.tensor([[3.0, -2.0, 0.8, 4.4, 1.8, 1.5, 0.4], [-7.0, 5.0, 0.9, 4.0, 1.7, 1.4, -2.5]])
    res = torch.tensor([[0.05, -0.08, 0.02, 0.1, -0.05, 0.03, 0.07], [-0.02, 0.04, -0.01, 0.0, 0.02, -0.04, -0.11]])
    seen = rois.clone()
    if turned:
        seen[:, 6] += math.pi
    if mirrored:
        seen = torch.as_tensor(_mirror(seen.numpy()), dtype=torch.float32)
    box = decode_residuals(seen, res).numpy()
    if mirrored:
        box = _mirror(box)
    back = decode_residuals(rois, unview_residuals(res, turned, mirrored)).numpy()
    np.testing.assert_allclose(box[:, :6], back[:, :6], atol=1e-5)
    # a box turned by pi is the same box
    np.testing.assert_allclose(np.cos(2 * (box[:, 6] - back[:, 6])), 1.0, atol=1e-6)


def test_two_views_average_the_scene_and_its_mirror_image():
    points, ground, rois, labels, scores = _scene()
    net = load("pointrcnn").network
    both, conf2 = net.refine(points, ground, rois, labels, scores, views=2)
    one, conf1 = net.refine(points, ground, rois, labels, scores, views=1)
    mirrored = points.copy()
    mirrored[:, 1] *= -1
    image, conf_m = net.refine(mirrored, ground, _mirror(rois), labels, scores, views=1)
    image = _mirror(image.numpy())
    np.testing.assert_allclose(conf2.numpy(), (conf1.numpy() + conf_m.numpy()) / 2, atol=1e-4)
    np.testing.assert_allclose(both[:, :3].numpy(), (one[:, :3].numpy() + image[:, :3]) / 2, atol=2e-3)
    np.testing.assert_allclose(both[:, 3:6].numpy(), np.sqrt(one[:, 3:6].numpy() * image[:, 3:6]), rtol=2e-3)
    assert not np.allclose(one.numpy(), image, atol=1e-3)  # the views do differ: the average is not a no-op
    assert net.inference.views == 4 and RefineInferenceParams().views == 4


def test_the_pedestrian_footprint_scales_only_pedestrians():
    points, ground, rois, labels, scores = _scene()
    net = load_detector("pointrcnn", ped_footprint=1.0).network
    full, conf = net.refine(points, ground, rois, labels, scores)
    net.inference = RefineInferenceParams(ped_footprint=0.5)
    half, conf_half = net.refine(points, ground, rois, labels, scores)
    np.testing.assert_allclose(half[1, 3:5].numpy(), full[1, 3:5].numpy() / 2, rtol=1e-6)
    np.testing.assert_allclose(half[0].numpy(), full[0].numpy())  # the car
    np.testing.assert_allclose(half[1, [0, 1, 2, 5, 6]].numpy(), full[1, [0, 1, 2, 5, 6]].numpy())
    np.testing.assert_allclose(conf_half.numpy(), conf.numpy())
    with pytest.raises(ParameterError, match="ped_footprint"):
        RefineInferenceParams(ped_footprint=0.1)


def test_views_are_checked_and_only_pointrcnn_takes_them(tmp_path, capsys):
    with pytest.raises(ParameterError, match="1, 2 or 4"):
        RefineInferenceParams(views=3)
    with pytest.raises(ParameterError, match="no options"):
        load_detector("pvrcnn", views=1)
    with pytest.raises(ParameterError, match="takes only"):
        load_detector("pointrcnn", view=1)
    assert load_detector("pointrcnn", views=1).network.inference.views == 1
    # one torch thread unless told otherwise (faster than two for these small networks on the 2-core machine)
    assert load_detector("pointrcnn").threads == 1 and load_detector("pointrcnn", threads=2).threads == 2
    frames = write_frames(tmp_path / "frames", 1)
    assert main(["detect", str(frames), str(tmp_path / "out"), "--views", "2"]) == 2
    assert "--views is an option of --model pointrcnn" in capsys.readouterr().err
    assert main(["detect", str(frames), str(tmp_path / "out"), "--model", "pointrcnn", "--views", "3"]) == 2
    assert "--views" in capsys.readouterr().err


def test_detector_specs_carry_pointrcnn_options():
    assert parse_spec("PointRCNN, 1 view=pointrcnn:w.pt,views=1") == ("PointRCNN, 1 view", "pointrcnn", "w.pt", {"views": 1})
    assert parse_spec("pointrcnn") == ("pointrcnn", "pointrcnn", None, {})
    assert parse_spec("pointrcnn,views=1,ped_footprint=1") == ("pointrcnn", "pointrcnn", None, {"views": 1, "ped_footprint": 1.0})
    with pytest.raises(ParameterError, match="options of pointrcnn"):
        parse_spec("baseline,views=2")
    with pytest.raises(ParameterError, match="takes a number"):
        parse_spec("pointrcnn,views=four")
    # an option pointrcnn does not have is named as an option (it once read as the model name '3')
    with pytest.raises(ParameterError, match="unknown option foo; pointrcnn takes views, ped_footprint"):
        parse_spec("pointrcnn,foo=3")

"""The pointrcnn detector: cluster proposals, canonical crops, refinement training, CLI, weights."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from curbside.cli.main import main
from curbside.detection.augment import Transform
from curbside.detection.boxes import iou_3d, read_kitti_label, read_seed_boxes
from curbside.detection.learned import build, load, save
from curbside.detection.learned.config import RefineConfig
from curbside.detection.learned.pointrcnn import crop_inputs
from curbside.detection.learned.pointrcnn_train import (Crops, RefineTrainParams, fit_refinement, frame_crops,
                                                         match_proposals)
from curbside.errors import ModelError
from curbside.io.kitti import read_calib

from ..scenes import CAR, PED, frame, write_frames

TINY = RefineConfig(pool_points=32, point_channels=(16, 32), head_channels=(32,))


def test_crops_are_canonical_a_turned_and_shifted_scene_gives_the_same_points():
    points, boxes, _ = frame(0)
    ground = np.full(len(points), -50.0)
    t = Transform(1.0, np.array([3.0, -2.0, 0.0]), 0.7)
    feats, glob = crop_inputs(points, ground, boxes[:1], np.array([0]), np.array([0.9]), TINY)
    feats2, glob2 = crop_inputs(t.apply_points(points), ground, t.apply_boxes(boxes[:1]), np.array([0]), np.array([0.9]), TINY)
    rows = lambda f: np.unique(np.round(f[0], 4), axis=0)  # noqa: E731 (the pooled set, not its order)
    np.testing.assert_allclose(rows(feats), rows(feats2), atol=2e-3)
    # the car's points are inside its box: relative coordinates within the enlarged half-size
    assert np.abs(feats[0, :, :3]).max() <= 1.0 + 1e-6
    np.testing.assert_allclose(glob[0, :2], [1, 0])  # class one-hot: a car
    assert not np.allclose(glob[0, 7:10], glob2[0, 7:10])  # the sensor is seen from another side after the shift


def test_proposals_are_matched_to_the_truth_they_cover():
    truth = np.vstack([CAR, PED])
    rois = np.vstack([CAR + [0.5, 0.3, 0, 0, 0, 0, 0.1], PED + [0.3, 0, 0, 0, 0, 0, 0], PED + [2.0, 0, 0, 0, 0, 0, 0],
                      CAR + [20.0, 0, 0, 0, 0, 0, 0]])
    matched = match_proposals(rois, np.array([0, 1, 1, 0]), truth, np.array([0, 1]))
    np.testing.assert_allclose(matched[0], CAR)
    np.testing.assert_allclose(matched[1], PED)
    assert np.isnan(matched[2:]).all()  # a pedestrian 2 m off, a car 20 m off: background
    # a pedestrian proposal never takes a car's box
    assert np.isnan(match_proposals(CAR[None], np.array([1]), CAR[None], np.array([0]))).all()


def _training_crops(model, count=6):
    rng = np.random.default_rng(0)
    parts = []
    for seed in range(count):
        points, boxes, labels = frame(seed)
        parts.append(frame_crops(model, points, boxes, np.array([0, 1]), rng))
    return Crops.concat(parts)


def test_a_tiny_refinement_trains_and_its_loss_falls():
    torch.manual_seed(0)
    model = build("pointrcnn", TINY)
    crops = _training_crops(model)
    assert len(crops) >= 6 and np.isfinite(crops.truth[:, 0]).sum() >= 6
    history = fit_refinement(model, crops, RefineTrainParams(epochs=60, batch=8, lr=5e-3))
    assert np.mean(history[-5:]) < 0.6 * np.mean(history[:5])
    points, _, _ = frame(9)
    dets = model.detect(torch.as_tensor(points))
    assert dets[0].shape[1] == 7 and len(dets[1]) == len(dets[2]) and bool(((dets[1] >= 0) & (dets[1] <= 1)).all())


def test_detect_with_pointrcnn_writes_kitti_lines_with_a_score(tmp_path):
    model = build("pointrcnn", TINY)
    path = save(model, tmp_path / "w.pt", {"note": "untrained"})
    frames = write_frames(tmp_path / "frames", n=1)
    assert main(["detect", str(frames), str(tmp_path / "out"), "--model", "pointrcnn", "--weights", str(path)]) == 0
    calib = read_calib(tmp_path / "out" / "calib.txt")
    lines = (tmp_path / "out" / "label_2" / "000000.txt").read_text().splitlines()
    assert lines and all(len(line.split()) == 16 for line in lines)
    kitti, labels, scores = read_kitti_label(tmp_path / "out" / "label_2" / "000000.txt", calib)
    boxes, labels2, _ = read_seed_boxes(tmp_path / "out" / "boxes" / "000000.txt")
    assert labels == labels2 and np.all((scores > 0) & (scores <= 1))
    np.testing.assert_allclose(kitti[:, :3], boxes[:, :3], atol=0.01)


def test_pointrcnn_weights_of_another_version_are_refused(tmp_path):
    path = save(build("pointrcnn", TINY), tmp_path / "w.pt")
    assert load(path).network.cfg == TINY
    record = torch.load(path, weights_only=True)
    record["curbside_version"] = "0.0.1"
    torch.save(record, tmp_path / "old.pt")
    with pytest.raises(ModelError, match="curbside 0.0.1"):
        load(tmp_path / "old.pt")
    record = torch.load(path, weights_only=True)
    record["config"].pop("pool_points")
    torch.save(record, tmp_path / "other.pt")
    with pytest.raises(ModelError, match="configuration"):
        load(tmp_path / "other.pt")


def test_detect_train_reads_several_folders(tmp_path, capsys):
    a = write_frames(tmp_path / "a", n=1)
    b = write_frames(tmp_path / "b", n=2)
    out = tmp_path / "w.pt"
    assert main(["detect", "train", str(a), str(b), str(out), "--model", "pointrcnn", "--epochs", "1"]) == 0
    assert "2 folders" in capsys.readouterr().out
    record = load(out).record["training"]
    assert record["dataset"] == [str(a), str(b)] and record["frames"] == 3 and record["epochs"] == 1
    assert main(["detect", "train", str(a), str(tmp_path / "missing"), str(out)]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_the_packaged_weights_load_and_are_small():
    from curbside.detection import get_detector
    from curbside.detection.learned import packaged_weights

    path = packaged_weights("pointrcnn")
    assert path.stat().st_size < 20e6
    det = get_detector("pointrcnn")
    training = det.record["training"]
    chain = [training]  # this run and the runs it went on from (--init)
    while "init" in chain[-1]:
        chain.append(chain[-1]["init"]["training"])
    assert all(t["augment"] for t in chain) and training["frames"] > 1000 and sum(t["epochs"] for t in chain) >= 8
    # every run of the chain trained on train seeds only: none of the test split's seeds (seed % 5 == 0)
    assert all(t["dataset"] and all(int(d.rsplit("_", 1)[1]) % 5 != 0 for d in t["dataset"]) for t in chain)
    # the synthetic car (a plain box sampled at 40 points/m2, ten times a simulated car's density) is unlike the
    # training cars and the trained confidence rates it low (~0.01): keep every refined box, judge the boxes
    from dataclasses import replace

    det.network.cfg = replace(det.network.cfg, score_threshold=0.0)
    points, truth, _ = frame(3)
    dets = det.predict(points)
    cars = dets.boxes[dets.labels == "Car"]
    assert len(cars) and iou_3d(cars, truth[:1]).max() > 0.6  # the synthetic car, refined by the trained weights


def test_an_untrained_net_votes_the_centre_of_a_crop_at_the_mean_of_its_object_points():
    from curbside.detection.learned.targets import decode_residuals

    model = build("pointrcnn", TINY).eval()
    points, boxes, _ = frame(0)
    ground = np.full(len(points), -50.0)
    roi = boxes[1:] + [0.3, -0.2, 0, 0, 0, 0, 0]  # a pedestrian proposal 0.36 m off its head
    feats, glob = crop_inputs(points, ground, roi, np.array([1]), np.array([0.5]), TINY)
    rois = torch.as_tensor(roi, dtype=torch.float32)
    with torch.no_grad():
        res, _ = model(torch.as_tensor(feats), torch.as_tensor(glob), torch.tensor([1]), torch.hypot(rois[:, 3], rois[:, 4]))
    # zero-initialised votes: equal weights, no offsets; the refined centre is the mean of the pooled object
    # points (the head hits, not the ground points of the enlarged crop), sizes and height untouched
    centre = decode_residuals(rois, res)[0].numpy()
    head = feats[0, :, 6] > 0.5  # height above the ground / 2: the head is 1.7 m up
    assert 0 < head.sum() < len(head)
    pooled = 3.0 * feats[0, head, 3:5].mean(axis=0)
    c, s = np.cos(roi[0, 6]), np.sin(roi[0, 6])
    np.testing.assert_allclose(centre[:2], roi[0, :2] + [c * pooled[0] - s * pooled[1], s * pooled[0] + c * pooled[1]], atol=1e-4)
    np.testing.assert_allclose(centre[2:], roi[0, 2:], atol=1e-5)
    assert np.linalg.norm(centre[:2] - boxes[1, :2]) < 0.06  # the head's hits lie within 3 cm of the body's axis


def test_weights_without_vote_layers_load_with_the_votes_off(tmp_path):
    model = build("pointrcnn", TINY)
    path = save(model, tmp_path / "w.pt")
    record = torch.load(path, weights_only=True)
    record["state_dict"] = {k: v for k, v in record["state_dict"].items() if not k.startswith("vote")}
    torch.save(record, tmp_path / "old.pt")
    old, new = load(tmp_path / "old.pt").network, load(path).network
    assert new.use_votes and not old.use_votes
    points, boxes, _ = frame(0)
    roi = boxes[1:] + [0.3, -0.2, 0, 0, 0, 0, 0]
    feats, glob = crop_inputs(points, np.full(len(points), -50.0), roi, np.array([1]), np.array([0.5]), TINY)
    args = (torch.as_tensor(feats), torch.as_tensor(glob), torch.tensor([1]), torch.tensor([float(np.hypot(*roi[0, 3:5]))]))
    with torch.no_grad():
        assert torch.count_nonzero(old(*args)[0]) == 0  # the untrained head alone keeps the proposal
        assert torch.count_nonzero(new(*args)[0][:, :2]) == 2  # the votes move it to the head's hits


def test_weights_without_votes_saved_again_still_load_with_the_votes_off(tmp_path):
    """Saving a net whose votes are off leaves the vote layers out, so the file loads as it was."""
    model = build("pointrcnn", TINY)
    record = torch.load(save(model, tmp_path / "w.pt"), weights_only=True)
    record["state_dict"] = {k: v for k, v in record["state_dict"].items() if not k.startswith("vote")}
    torch.save(record, tmp_path / "old.pt")
    old = load(tmp_path / "old.pt").network
    again = load(save(old, tmp_path / "again.pt")).network
    assert not old.use_votes and not again.use_votes
    assert not any(k.startswith("vote") for k in torch.load(tmp_path / "again.pt", weights_only=True)["state_dict"])


def test_a_pedestrian_hit_only_on_its_legs_gets_a_proposal():
    """Seen 20-50 m off nadir, a person's one hit is often low on its body: a lone point 0.45 m up is proposed."""
    from curbside.detection.learned.pointrcnn import PointRCNN

    points, _, _ = frame(0)
    points = points[np.linalg.norm(points[:, :2] - PED[:2], axis=1) > 0.6]  # the head's hits removed
    leg = np.array([[PED[0] + 0.15, PED[1], -50.0 + 0.45, 0.3]])
    boxes, labels, *_ = PointRCNN(TINY).proposals(np.vstack([points, leg]))
    peds = boxes[labels == 1]
    assert len(peds) and np.linalg.norm(peds[:, :2] - PED[:2], axis=1).min() < 0.3


def test_detect_train_goes_on_from_init_weights(tmp_path, capsys):
    a = write_frames(tmp_path / "a", n=1)
    torch.manual_seed(1)
    start = save(build("pointrcnn", TINY), tmp_path / "start.pt", {"epochs": 3, "dataset": ["/data/train/seed_10002"]})
    out = tmp_path / "w.pt"
    # a learning rate too small to move the weights: the result is the start, not a fresh net
    assert main(["detect", "train", str(a), str(out), "--init", str(start), "--epochs", "1", "--lr", "1e-12"]) == 0
    trained = load(out)
    assert trained.network.cfg == TINY and trained.record["training"]["init"] == {
        "weights": str(start), "training": {"epochs": 3, "dataset": ["/data/train/seed_10002"]}}  # its folders kept
    before = load(start).network.state_dict()
    for key, value in trained.network.state_dict().items():
        torch.testing.assert_close(value, before[key], atol=1e-6, rtol=0)
    assert main(["detect", "train", str(a), str(out), "--model", "pvrcnn", "--init", str(start)]) == 2
    assert "trains from scratch only" in capsys.readouterr().err
    (tmp_path / "junk.pt").write_bytes(b"not torch")
    assert main(["detect", "train", str(a), str(out), "--init", str(tmp_path / "junk.pt")]) == 2


def test_two_cars_side_by_side_get_a_proposal_each_from_the_fine_car_pass():
    """Two parked cars 0.3 m apart merge on the first pass's 0.5 m grid (and the low pass's 0.35 m one) into one
    cluster too wide for a car; the third pass (``car_cell`` 0.25 m) separates them."""
    from curbside.detection.boxes import iou_bev
    from curbside.detection.learned.pointrcnn import PointRCNN
    from curbside.detection.refine_params import RefineInferenceParams

    from ..scenes import surface_points

    rng = np.random.default_rng(3)
    # facing edges at y = -0.02 and 0.32: neighbouring cells on the 0.5 and 0.35 m grids, an empty cell between on the 0.25 m one
    cars = np.array([[5.0, -0.92, -50.0 + 0.75, 4.4, 1.8, 1.5, 0.0], [5.0, 1.22, -50.0 + 0.75, 4.4, 1.8, 1.5, 0.0]])
    ground = np.column_stack([rng.uniform(-12, 12, (4000, 2)), rng.normal(-50.0, 0.02, 4000)])
    xyz = np.vstack([ground, *[surface_points(c, rng, sides=False) for c in cars]])
    points = np.column_stack([xyz, rng.uniform(0, 1, len(xyz))])
    net = PointRCNN(TINY)

    def covered():
        boxes, labels, *_ = net.proposals(points)
        car_boxes = boxes[labels == 0]
        return iou_bev(cars, car_boxes).max(axis=1) if len(car_boxes) else np.zeros(2)

    assert (covered() < 0.5).all()
    net.inference = RefineInferenceParams(car_cell=0.25)
    assert (covered() > 0.5).all()


def test_a_pedestrian_under_a_crown_is_scored_down_and_nothing_else():
    """Points more than 2.5 m over the ground within 1 m of a refined pedestrian (a tree crown) multiply its score by
    ``ped_crown``; a pedestrian with the crown 1.5 m away and a car under it keep theirs; ``crown_radius`` and
    ``crown_height`` move those limits; 1 leaves every score."""
    from dataclasses import replace

    from curbside.detection.learned.pointrcnn import PointRCNN

    net = PointRCNN(TINY)
    boxes = torch.tensor([[0.0, 0.0, -49.1, 0.45, 0.45, 1.75, 0.0], [10.0, 0.0, -49.1, 0.45, 0.45, 1.75, 0.0],
                          [20.0, 0.0, -49.2, 4.4, 1.8, 1.5, 0.0]])
    scores, labels = torch.tensor([0.8, 0.6, 0.9]), torch.tensor([1, 1, 0])
    pts = np.array([[0.6, 0.3, -47.0, 0.5],    # 3 m over the ground, 0.67 m from the first pedestrian
                    [11.5, 0.0, -47.0, 0.5],   # 1.5 m from the second
                    [20.0, 0.5, -47.0, 0.5],   # over the car
                    [10.2, 0.0, -48.0, 0.5]])  # 2 m up only
    ground = np.full(len(pts), -50.0)
    net.inference = replace(net.inference, ped_crown=0.5)
    torch.testing.assert_close(net._crown_scores(boxes, scores, labels, pts, ground), torch.tensor([0.4, 0.6, 0.9]))
    # the crown's reach and height are fields: 2 m reaches the second pedestrian, 1.9 m up makes the 2 m point a crown
    net.inference = replace(net.inference, crown_radius=2.0)
    torch.testing.assert_close(net._crown_scores(boxes, scores, labels, pts, ground), torch.tensor([0.4, 0.3, 0.9]))
    net.inference = replace(net.inference, crown_radius=0.5, crown_height=1.9)
    torch.testing.assert_close(net._crown_scores(boxes, scores, labels, pts, ground), torch.tensor([0.8, 0.3, 0.9]))
    net.inference = replace(net.inference, ped_crown=1.0)
    torch.testing.assert_close(net._crown_scores(boxes, scores, labels, pts, ground), scores)

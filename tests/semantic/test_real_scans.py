"""Real SemanticKITTI scans (skipped when ../shared/data is absent)."""
import numpy as np

from curbside import classes as C
from curbside.io.kitti import read_bin
from curbside.semantic import ModelParams, classify, classify_labels, fit, load_model
from curbside.semantic import labels as L
from curbside.semantic.dataset import labelled_scan

from ..conftest import shared_file


def test_trained_on_one_sequence_classifies_another():
    """Trained on one scan of sequence 03, a scan of sequence 05 (another street) is mostly right."""
    train_scan = shared_file("semantickitti/sequences/03/velodyne/000000.bin")
    test_scan = shared_file("semantickitti/sequences/05/velodyne/000000.bin")
    model = fit([labelled_scan(train_scan)], ModelParams(max_iter=30, samples_per_class=800, stages=1))
    truth = labelled_scan(test_scan).point_labels
    pred = classify_labels(read_bin(test_scan, labels=False), model)
    scored = truth != L.IGNORE
    assert (pred[scored] == truth[scored]).mean() > 0.45  # one scan of training; the most common class alone: 0.26
    ground = np.isin(truth, (L.ROAD, L.SIDEWALK, L.OTHER_GROUND))
    assert np.isin(pred[ground], (L.ROAD, L.SIDEWALK, L.OTHER_GROUND)).mean() > 0.9


def test_packaged_model_on_a_real_scan():
    """The shipped model loads and labels an HDL-64 scan (one it was trained on: a behaviour check,
    not a figure; benchmarks/real_scans.py gives the leave-one-sequence-out figures)."""
    scan = shared_file("semantickitti/sequences/00/velodyne/000000.bin")
    model = load_model()
    assert model.training["scans"]
    codes = classify(read_bin(scan, labels=False), model)
    truth = labelled_scan(scan).point_labels
    assert np.mean(codes[truth == L.ROAD] == C.ROAD) > 0.8
    assert np.mean(codes[truth == L.WALL] == C.WALL) > 0.75  # 0.78 with the two-stage model (0.8+ with one)


def test_smoothing_on_a_real_scan():
    """classify() smooths by default: on an HDL-64 scan (05/000000, one the packaged model was trained
    on: a behaviour check, not a figure) a few per cent of the points change, and road, sidewalk and
    wall agree with the truth about as often as unsmoothed."""
    scan = shared_file("semantickitti/sequences/05/velodyne/000000.bin")
    cloud = read_bin(scan, labels=False)
    model = load_model()
    smoothed = classify_labels(cloud, model)
    raw = classify_labels(cloud, model, smooth=None)
    assert 0.001 < (smoothed != raw).mean() < 0.1
    truth = labelled_scan(scan).point_labels
    for c in (L.ROAD, L.SIDEWALK, L.WALL):
        assert np.mean(smoothed[truth == c] == c) >= np.mean(raw[truth == c] == c) - 0.01

"""Object metrics: known predictions give known numbers."""
import numpy as np
import pytest

from curbside.evaluation import objects as ev


def test_accuracy_table_and_confusion():
    y = np.array([5, 5, 5, 4, 4, 67, 68, 70])
    p = np.array([5, 5, 4, 4, 5, 67, 70, 70])
    t = ev.accuracy_table(y, p, (5, 4, 68, 67, 70))
    assert t["overall"] == pytest.approx(5 / 8)
    assert t["per_class"] == pytest.approx({"tree": 2 / 3, "bush": 0.5, "pedestrian": 0.0, "pole": 1.0, "wall": 1.0})
    cm = ev.confusion_matrix(y, p, (5, 4, 68, 67, 70))
    assert cm.sum() == 8 and cm[0].tolist() == [2, 1, 0, 0, 0] and cm[2].tolist() == [0, 0, 0, 0, 1]


def test_point_scores():
    truth = np.array([67, 67, 67, 70, 70, 2])
    pred = np.array([67, 67, 70, 70, 70, 67])
    s = ev.point_scores(truth, pred, (67, 70))
    assert s["pole"]["recall"] == pytest.approx(2 / 3) and s["pole"]["precision"] == pytest.approx(2 / 3)
    assert s["wall"]["recall"] == 1.0 and s["wall"]["precision"] == pytest.approx(2 / 3)


def test_segmentation_quality_counts_over_and_under():
    # truth 1 split in two predictions (over), truths 2 and 3 merged in one prediction (under), truth 4 exact.
    true = np.repeat([1, 2, 3, 4], 20)
    pred = np.concatenate([np.repeat([1, 2], 10), np.repeat(3, 40), np.repeat(4, 20)])
    q = ev.segmentation_quality(pred, true)
    assert q["truth_objects"] == 4 and q["predicted_objects"] == 4
    assert q["over_segmented"] == 1 and q["under_segmented_predictions"] == 1
    assert q["matched"] == 1 and q["missed"] == 0


def test_paper_experiment_layout(synthetic_objects, tmp_path):
    from curbside.objects import dataset as ds

    mix = ds.paper_mix(synthetic_objects, total=50)
    exp = ev.paper_experiment(mix, n_test=10, bpnn_iterations=100)
    assert set(exp["results"]) == {"bpnn", "decision_tree", "svm", "gradient_boosting_extended"}
    assert exp["n_train"] == 39 and exp["n_test"] == 10
    for r in exp["results"].values():
        assert 0 <= r["overall"] <= 1 and len(r["confusion"]) == 5
    lines = ev.format_table(exp)
    assert lines[-1].startswith("paper") and "91.5%" in lines[-1]
    png = ev.plot_confusion(exp["results"]["bpnn"]["confusion"], exp["classes"], tmp_path / "cm.png")
    assert png.stat().st_size > 1000


def test_repeated_experiment_averages_draws(synthetic_objects):
    exp = ev.repeated_paper_experiment(synthetic_objects, seeds=(0, 1), n_test=10, bpnn_iterations=50, mix_total=50)
    r = exp["results"]["decision_tree"]
    assert len(r["overall_per_draw"]) == 2
    assert r["overall"] == pytest.approx(np.mean(r["overall_per_draw"]))
    assert np.asarray(r["confusion"]).sum() == 20 and r["n_test"] == 20

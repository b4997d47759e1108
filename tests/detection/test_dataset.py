"""The simulated data set: split by seed, scene types from the seed, frames with a car and a pedestrian."""
from __future__ import annotations

import numpy as np

from curbside.detection.dataset import (DatasetParams, build_dataset, load_frame, load_index, parse_seeds, seed_setup,
                                        split_of)


def test_split_and_setup_depend_on_the_seed_only():
    p = DatasetParams()
    seeds = range(1000, 1200)
    splits = [split_of(s, p) for s in seeds]
    assert splits.count("test") == 40  # 80/20 by seed
    a, b = seed_setup(1234, p), seed_setup(1234, p)
    assert a[0] == b[0] and a[2] == b[2]
    kinds = {seed_setup(s, p)[0] for s in seeds}
    modes = {seed_setup(s, p)[2].mode for s in seeds}
    assert kinds == {"single", "multi"} and modes == {"hover", "drift"}
    assert parse_seeds("5:8") == [5, 6, 7] and parse_seeds("1,4") == [1, 4]


def test_build_resumes_and_every_frame_has_both_classes(tmp_path):
    p = DatasetParams(frames_per_seed=2, street_length=60.0)
    n = build_dataset(tmp_path, [10, 11], p)
    records = load_index(tmp_path)
    assert len(records) == n > 0
    assert build_dataset(tmp_path, [10, 11], p) == 0  # seeds already there are skipped
    for rec in records:
        assert rec.split == split_of(rec.seed, p)
        points, boxes, labels = load_frame(rec)
        assert points.shape[1] == 4 and len(points) > 10000
        assert {"Car", "Pedestrian"} <= set(labels) and boxes.shape == (len(labels), 7)
        assert (rec.velodyne.parent.parent / "label_2" / rec.velodyne.name.replace(".bin", ".txt")).is_file()
    assert {r.split for r in records} <= {"train", "test"}
    assert np.all([r.seed in (10, 11) for r in records])

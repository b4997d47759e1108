"""Fixtures for the object tests: synthetic labelled streets built from known shapes."""
from __future__ import annotations

import numpy as np
import pytest

from curbside import classes as C

from . import shapes as S


def synthetic_street(seed: int):
    """A 20 m x 20 m patch with one of each object kind at random, well separated positions."""
    rng = np.random.default_rng(seed)
    slots = [(x, y) for x in (-7, -2.5, 2.5, 7) for y in (-6, 0)]
    rng.shuffle(slots)
    parts = []
    makers = [
        (lambda x, y: S.tree(rng, x, y, n=int(rng.integers(2500, 5000)), trunk_height=rng.uniform(2, 3.5),
                             crown_radius=rng.uniform(1.3, 2.2)), C.TREE),
        (lambda x, y: S.bush(rng, x, y, n=int(rng.integers(600, 1500)), radius=rng.uniform(0.5, 1.1),
                             height=rng.uniform(0.7, 1.4)), C.BUSH),
        (lambda x, y: S.pole(rng, x, y, n=int(rng.integers(250, 600)), height=rng.uniform(3, 8)), C.POLE),
        (lambda x, y: S.pedestrian(rng, x, y, n=int(rng.integers(300, 700)), height=rng.uniform(1.5, 1.9)), C.PEDESTRIAN),
        (lambda x, y: S.box(rng, x, y, rng.uniform(3.8, 4.6), rng.uniform(1.7, 1.9), 0.3, rng.uniform(1.4, 1.7),
                            int(rng.integers(1500, 3000)), yaw=rng.uniform(0, np.pi)), C.VEHICLE),
        (lambda x, y: S.pole(rng, x, y, n=int(rng.integers(200, 400)), height=rng.uniform(2.5, 4)), C.POLE),
        (lambda x, y: S.pedestrian(rng, x, y, n=int(rng.integers(200, 500)), height=rng.uniform(1.6, 1.8)), C.PEDESTRIAN),
        (lambda x, y: S.bush(rng, x, y, n=int(rng.integers(500, 900)), radius=rng.uniform(0.4, 0.8),
                             height=rng.uniform(0.6, 1.0)), C.BUSH),
    ]
    for (x, y), (make, code) in zip(slots, makers):
        parts.append((make(x, y), code))
    parts.append((S.wall(rng, -9, 9, 9.0, rng.uniform(2, 6), int(rng.integers(4000, 8000))), C.WALL))
    return S.scene(rng, parts)


@pytest.fixture(scope="session")
def synthetic_objects():
    """An ObjectDataset from 24 synthetic streets."""
    from curbside.objects.dataset import ObjectDataset, objects_from_cloud

    sets = []
    for seed in range(24):
        xyz, cls, _ = synthetic_street(seed)
        sets.append(objects_from_cloud(xyz, cls, source=f"syn{seed}"))
    return ObjectDataset.concat(sets)


@pytest.fixture(scope="session")
def trained_model(synthetic_objects):
    from curbside.objects.classify import ObjectClassifier

    return ObjectClassifier("random_forest", "extended").fit(synthetic_objects.matrix("extended"), synthetic_objects.y)


@pytest.fixture(scope="session")
def model_file(trained_model, tmp_path_factory):
    from curbside.objects.classify import save_model

    return save_model(trained_model, tmp_path_factory.mktemp("model") / "synthetic.joblib", "test model")

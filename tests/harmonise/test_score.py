import numpy as np
import pytest

from curbside.errors import ParameterError
from curbside.harmonise.score import VoxelEvidence, Weights, criterion_scores, parse_weights, vote


def test_default_weights_are_the_papers():
    w = Weights()
    assert (w.recency, w.rgb, w.resolution, w.metadata) == (0.4, 0.2, 0.2, 0.2)
    assert parse_weights("recency=0.4,rgb=0.2,resolution=0.2,metadata=0.2") == w
    assert parse_weights("metadata=1") == Weights(0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("text, message", [
    ("recency=0.5,rgb=0.2,resolution=0.2,metadata=0.2", "sum to 1.1"),
    ("recency=0.4,colour=0.6", "unknown criterion 'colour'"),
    ("recency=abc", "not a number"),
    ("recency=0.5,recency=0.5", "given twice"),
    ("recency", "NAME=VALUE"),
    ("recency=1.5,rgb=-0.5", "out of range"),
])
def test_bad_weights_say_what_is_wrong(text, message):
    with pytest.raises(ParameterError, match=message):
        parse_weights(text)


def _evidence(latest, rgb, spacing=(0.01, 0.3), metadata=(2, 6)):
    count = np.ones((2, len(latest[0])), np.int64)
    return VoxelEvidence(count, np.array(rgb, bool), np.array(latest, float), np.array(spacing), np.array(metadata))


def test_scan_wins_with_recency_rgb_resolution():
    ev = _evidence([[2e9, 2e9], [1.6e9, 1.6e9]], [[1, 1], [0, 0]])
    s = criterion_scores(ev)
    assert s[:, 0, 0].tolist() == [1, 1, 1, 0] and s[:, 1, 0].tolist() == [0, 0, 0, 1]
    winner, total = vote(ev, Weights())
    assert winner.tolist() == [0, 0]
    assert np.allclose(total[:, 0], [0.8, 0.2])


def test_newer_national_wins_and_metadata_weight_flips_it():
    # national newer: 0.4 + 0.2 (metadata) = 0.6 against rgb + resolution 0.4
    ev = _evidence([[1.6e9], [2e9]], [[1], [0]])
    assert vote(ev, Weights())[0].tolist() == [1]
    ev = _evidence([[2e9], [1.6e9]], [[1], [0]])
    assert vote(ev, parse_weights("metadata=1"))[0].tolist() == [1]


def test_tie_goes_to_recency_then_lower_id():
    # same time, both coloured: both win recency and rgb; the scan resolution, the national metadata
    ev = _evidence([[1e9], [1e9]], [[1], [1]])
    winner, total = vote(ev, Weights())
    assert np.allclose(total[:, 0], [0.8, 0.8]) and winner.tolist() == [0]


def test_absent_source_cannot_win():
    ev = VoxelEvidence(np.array([[0], [3]]), np.array([[0], [0]], bool), np.array([[-np.inf], [1e9]]),
                       np.array([0.01, 0.3]), np.array([2, 6]))
    assert vote(ev, Weights())[0].tolist() == [1]

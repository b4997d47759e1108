"""Stretches of a walk whose plan drift has no evidence (no control point, no plan overlap rows)."""
import numpy as np

from curbside.registration.evidence import unsupported_spans


def test_a_stretch_without_rows_or_control_points_is_reported_and_evidence_holds_its_reach():
    rng = np.random.default_rng(0)
    rows = np.concatenate([rng.uniform(0, 50, 5000), rng.uniform(100, 130, 4000), rng.uniform(200, 230, 30)])
    spans = unsupported_spans(0.0, 230.0, rows, np.array([49.0, 109.0, 217.0]))
    # 50-100: rows end at 50 (held to 55), rows from 100 (held from 95); 130-217: 30 rows in 30 s are too few
    assert spans == [(55.0, 95.0), (135.0, 212.0)]


def test_short_gaps_and_a_walk_full_of_evidence_report_nothing():
    rows = np.random.default_rng(1).uniform(0, 100, 10_000)
    assert unsupported_spans(0.0, 100.0, rows, np.zeros(0)) == []
    gap = np.concatenate([rows[rows < 40], rows[rows > 55]])      # 15 s gap: held 5 s from each side
    assert unsupported_spans(0.0, 100.0, gap, np.zeros(0), min_span=10.0) == []
    assert unsupported_spans(0.0, 100.0, gap, np.zeros(0), min_span=4.0) == [(45.0, 50.0)]


def test_no_evidence_at_all_is_one_span_over_the_walk():
    assert unsupported_spans(0.0, 60.0, np.zeros(0), np.zeros(0)) == [(0.0, 60.0)]

"""The ground step of ``curbside demo`` runs on its own and writes what it says."""
from __future__ import annotations

from curbside.cli.demo_ground import run_demo, synthetic_street_frame


def test_demo_ground_writes_cloud_dtm_and_report(tmp_path):
    """On the synthetic frame (the simulated one would compile the simulator here; tests/simulate test it)."""
    from curbside.cloud import Cloud

    xyz, truth, ring = synthetic_street_frame(3)
    lines = run_demo(tmp_path, 3, frame=(Cloud(xyz, ring=ring), truth, "synthetic VLP-16 street frame"))
    assert len(lines) == 3 and "CSF" in lines[0] and "type I" in lines[1] and lines[0].startswith("synthetic")
    for name in ("ground.laz", "ground_dtm.asc", "ground_eval.json", "ground_eval.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_synthetic_street_frame_is_a_vlp16_frame():
    xyz, ground, ring = synthetic_street_frame(0)
    assert 25_000 < len(xyz) <= 16 * 1800
    assert set(ring.tolist()) == set(range(16))
    assert 0.2 < ground.mean() < 0.5
    # Road points lie on the road plane (grade 2 %), within the range noise.
    road = ground & (abs(xyz[:, 1]) < 3.0)
    assert abs(xyz[road, 2] - 0.02 * xyz[road, 0]).max() < 0.1

"""curbside register SCAN OUT --control GCP.csv: every point out, in order, in the control points' CRS,
with the residual report beside it; bad input is one line and exit 2."""
import json

import numpy as np
import pytest

import curbside
from curbside.cli.main import main
from curbside.cloud import Cloud

ASPHALT, PAINT = 62 * 257, 242 * 257
YAW, OFFSET = 0.4, np.array([121500.0, 487200.0, 1.2])


def _national(xyz):
    c, s = np.cos(YAW), np.sin(YAW)
    return np.asarray(xyz) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]).T + OFFSET


def _dashes():
    """Dutch dashes (3 m, 9 m gaps, 0.15 m wide) on two lines; (4, 2) corners each."""
    out = []
    for v, starts in ((-1.75, (1.5, 13.5, 25.5)), (1.75, (7.5, 19.5))):  # 3 + 2 dashes: no central symmetry
        for s in starts:
            out.append(np.array([[s, v - 0.075], [s + 3, v - 0.075], [s + 3, v + 0.075], [s, v + 0.075]]))
    return out


def _scan(paint=True, seed=0):
    rng = np.random.default_rng(seed)
    a, b = np.meshgrid(np.arange(0, 30, 0.02), np.arange(-2.1, 2.1, 0.02))
    x = a.ravel() + rng.uniform(0, 0.02, a.size)
    y = b.ravel() + rng.uniform(0, 0.02, b.size)
    z = 0.01 * x + rng.normal(0, 0.002, x.size)
    rgb = np.full((x.size, 3), ASPHALT, dtype=np.float64)
    if paint:
        for d in _dashes():
            inside = (x >= d[0, 0]) & (x <= d[1, 0]) & (y >= d[0, 1]) & (y <= d[2, 1])
            rgb[inside] = PAINT
    rgb = np.clip(rgb * rng.normal(1, 0.03, rgb.shape), 0, 65535).astype(np.uint16)
    t = x / 0.8  # one pass along the road at 0.8 m/s; the phone's height drifts 5 cm over it
    true = np.column_stack([x, y, z])
    observed = true + np.column_stack([np.zeros_like(t), np.zeros_like(t), 0.05 * np.sin(t / 10)])
    return Cloud(observed, {"rgb": rgb, "gps_time": t}), true


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("reg")
    cloud, true = _scan()
    curbside.write(cloud, d / "scan.laz")
    corners = np.concatenate([np.column_stack([c, 0.01 * c[:, 0]]) for c in _dashes()])
    gcp = _national(corners[::2])
    rows = ["id,x,y,z,note"] + [f"P{k},{x:.4f},{y:.4f},{z:.4f},corner" for k, (x, y, z) in enumerate(gcp)]
    (d / "gcp.csv").write_text("\n".join(rows) + "\n")
    (d / "gcp2.csv").write_text("\n".join(rows[:3]) + "\n")
    return d, true


def test_register_writes_every_point_in_order_in_the_national_crs(files):
    d, true = files
    assert main(["register", str(d / "scan.laz"), str(d / "out.laz"), "--control", str(d / "gcp.csv"),
                 "--fit-points", "30000", "--drift-iterations", "4"]) == 0
    out = curbside.read(d / "out.laz")
    assert len(out) == len(true)
    assert out.crs is not None and out.crs.to_epsg() == 7415
    err = np.linalg.norm(out.xyz - _national(true), axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.02
    report = json.loads((d / "out_registration.json").read_text())
    assert report["summary"]["matched"] >= 3
    assert {r["id"] for r in report["control_points"]} == {f"P{k}" for k in range(10)}
    assert (d / "out_registration.png").stat().st_size > 0


def test_fewer_than_three_control_points_is_one_line(files, capsys):
    d, _ = files
    assert main(["register", str(d / "scan.laz"), str(d / "o2.laz"), "--control", str(d / "gcp2.csv")]) == 2
    err = capsys.readouterr().err
    assert "at least 3" in err and err.count("\n") == 1
    assert not (d / "o2.laz").exists() and not (d / "o2_registration.json").exists()


def test_no_markings_is_one_line(files, tmp_path, capsys):
    d, _ = files
    cloud, _ = _scan(paint=False)
    curbside.write(cloud, tmp_path / "plain.laz")
    assert main(["register", str(tmp_path / "plain.laz"), str(tmp_path / "o.laz"), "--control", str(d / "gcp.csv")]) == 2
    assert "no markings" in capsys.readouterr().err
    assert not (tmp_path / "o.laz").exists()

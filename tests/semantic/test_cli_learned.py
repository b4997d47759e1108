"""``curbside roads FRAME OUT --method learned`` on a frame that is not in its sensor's frame."""
import numpy as np

from curbside import Cloud, write
from curbside.cli.main import main


def test_learned_on_a_scan_moved_off_its_sensor_is_a_one_line_error(tmp_path, capsys):
    rng = np.random.default_rng(0)
    n = 20000
    r, az = rng.uniform(3, 40, n), rng.uniform(-np.pi, np.pi, n)
    xyz = np.column_stack([r * np.cos(az), r * np.sin(az), np.full(n, -1.7)]) + np.array([455_000.0, 5_400_000.0, 50.0])
    src = tmp_path / "moved.laz"
    write(Cloud(xyz, {"intensity": np.full(n, 10, dtype=np.uint16)}), src)
    # named a street frame, it reaches the learned classifier, which refuses it (not a traceback, no output)
    code = main(["roads", str(src), str(tmp_path / "out.laz"), "--method", "learned", "--data-kind", "street_frame"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "sensor origin (0, 0, 0) is not inside the scan" in err
    assert not (tmp_path / "out.laz").exists()

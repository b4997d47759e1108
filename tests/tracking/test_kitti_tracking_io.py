"""KITTI tracking files and detect folders: round trips, frame conversions, one-line errors."""
import numpy as np
import pytest

from curbside.errors import FormatError, InputFileError
from curbside.io.kitti_tracking import (camera_to_tracker, read_detections, read_tracking, table_from_boxes,
                                        tracker_to_camera, write_tracking)

LINE = "0 5 Car 0.00 0 -1.5 10 20 30 40 1.50 1.60 3.90 2.00 1.70 15.00 -1.20 0.8"


def test_round_trip(tmp_path):
    boxes = np.array([[15.0, -2.0, 0.95, 1.2 - np.pi / 2, 3.9, 1.6, 1.5], [8.0, 3.0, 0.88, 0.1, 0.8, 0.6, 1.76]])
    table = table_from_boxes([0, 2], [1, 2], ["Car", "Pedestrian"], boxes, [0.9, 0.5])
    path = write_tracking(table, tmp_path / "t.txt")
    back = read_tracking(path)
    assert back.frame.tolist() == [0, 2] and back.track_id.tolist() == [1, 2]
    np.testing.assert_allclose(back.boxes(), boxes, atol=1e-5)
    np.testing.assert_allclose(back.score, [0.9, 0.5])
    frames = list(back.frames())
    assert [f[0] for f in frames] == [0, 1, 2] and len(frames[1][1]) == 0  # the empty frame is there


def test_camera_frame_conversion():
    loc, hwl, ry = np.array([[2.0, 1.7, 15.0]]), np.array([[1.5, 1.6, 3.9]]), np.array([0.0])
    box = camera_to_tracker(loc, hwl, ry)[0]
    # forward 15 m, 2 m to the right (y = -2), centre half a height above the bottom, facing camera +x (right)
    np.testing.assert_allclose(box, [15.0, -2.0, -1.7 + 0.75, -np.pi / 2, 3.9, 1.6, 1.5])
    back = tracker_to_camera(box[None])
    np.testing.assert_allclose(back[0], loc)
    np.testing.assert_allclose(back[1], hwl)
    np.testing.assert_allclose(back[2], ry, atol=1e-12)


def test_detect_folder(tmp_path):
    (tmp_path / "label_2").mkdir()
    (tmp_path / "label_2" / "000000.txt").write_text(" ".join(LINE.split()[2:]) + "\n")
    (tmp_path / "label_2" / "000001.txt").write_text("")  # a frame with no detections
    (tmp_path / "label_2" / "000002.txt").write_text(" ".join(LINE.split()[2:]) + "\n")
    table = read_detections(tmp_path)
    assert table.frame.tolist() == [0, 2] and table.n_frames == 3
    assert [f[0] for f in table.frames()] == [0, 1, 2]


@pytest.mark.parametrize("text, message", [
    (LINE.rsplit(" ", 2)[0] + "\n", "columns"),
    (LINE.replace("15.00", "nan") + "\n", "NaN"),
    (LINE.replace("0 5 Car", "3 5 Car", 1) + "\n" + LINE + "\n", "sorted by frame"),
    (LINE + "\n" + LINE.rsplit(" ", 1)[0] + "\n", "score"),
    (LINE.replace("1.50", "x") + "\n", "non-numeric"),
])
def test_bad_files(tmp_path, text, message):
    path = tmp_path / "d.txt"
    path.write_text(text)
    with pytest.raises(FormatError, match=message) as err:
        read_tracking(path)
    assert "\n" not in str(err.value)


def test_missing(tmp_path):
    with pytest.raises(InputFileError):
        read_tracking(tmp_path / "none.txt")
    with pytest.raises(InputFileError, match="no label_2"):
        read_detections(tmp_path)


def test_reads_the_real_labels(shared_data):
    table = read_tracking(shared_data / "kitti_tracking" / "label_02" / "0000.txt")
    assert len(table) == 1089 and table.frame.max() == 153
    assert set(table.type) >= {"Car", "Pedestrian", "Van", "DontCare"}

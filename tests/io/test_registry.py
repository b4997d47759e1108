"""The format registry's checks around every read and write: outputs that cannot be written, an
output that is the input, a CRS a format cannot hold, and the final name of a temporary output."""
import logging
from pathlib import Path

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import InputFileError
from curbside.io.registry import check_writable, output_name


def test_crs_loss_is_warned(tmp_path, caplog):
    c = Cloud(np.zeros((3, 3)), crs="EPSG:28992")
    with caplog.at_level(logging.WARNING):
        curbside.write(c, tmp_path / "a.ply")
    assert "cannot hold a CRS" in caplog.text and "Amersfoort" in caplog.text


def test_output_path_problems_are_one_line_errors(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputFileError, match="is a file, not a folder"):
        check_writable(tmp_path / "afile" / "x.laz")
    (tmp_path / "adir.las").mkdir()
    with pytest.raises(InputFileError, match="is a folder"):
        curbside.write(Cloud(np.zeros((2, 3))), tmp_path / "adir.las")


def test_output_that_is_the_input_is_refused_even_through_a_link(tmp_path):
    src = curbside.write(Cloud(np.zeros((2, 3))), tmp_path / "a.laz")
    (tmp_path / "link.laz").symlink_to(src)
    for out in (src, tmp_path / "link.laz"):
        with pytest.raises(InputFileError, match="never overwrites its input"):
            check_writable(out, inputs=[src])
    assert check_writable(tmp_path / "b.laz", inputs=[src]) == tmp_path / "b.laz"


def test_output_name_turns_a_temporary_path_into_the_final_one():
    assert output_name("/d/.scan.k2j_9x.tmp.e57") == Path("/d/scan.e57")
    assert output_name("/d/.a.b.x1y2.tmp.copc.laz") == Path("/d/a.b.copc.laz")
    assert output_name("/d/plain.laz") == Path("/d/plain.laz")

"""Inputs of a tiled run named by a folder or a glob: point files of other formats are refused, never
silently left out (their points would be missing from the output)."""
from __future__ import annotations

import pytest

import curbside
from curbside.errors import InputFileError
from curbside.pipeline.index import expand_inputs

from .conftest import terrain


@pytest.fixture
def mixed(tmp_path):
    """A folder with a LAZ sheet, a PLY of other points and a README.txt."""
    folder = tmp_path / "mixed"
    folder.mkdir()
    cloud = terrain(n_per_m2=0.05, size=(64.0, 64.0))
    curbside.write(cloud, folder / "a.laz")
    curbside.write(cloud, folder / "b.ply")
    (folder / "README.txt").write_text("survey notes\n")
    return folder


def test_a_folder_with_a_ply_is_refused_naming_the_file_and_the_conversion(mixed):
    with pytest.raises(InputFileError) as err:
        expand_inputs(mixed)
    message = str(err.value)
    assert "b.ply" in message and f"curbside convert {mixed / 'b.ply'} {mixed / 'b.laz'}" in message
    assert "\n" not in message


def test_a_glob_matching_a_ply_is_refused(mixed):
    with pytest.raises(InputFileError, match="b.ply"):
        expand_inputs(str(mixed / "*"))


def test_las_laz_only_folders_and_patterns_pass_and_text_files_are_not_point_files(mixed):
    (mixed / "b.ply").unlink()
    assert [p.name for p in expand_inputs(mixed)] == ["a.laz"]  # README.txt is not refused
    (mixed / "c.ply").write_bytes(b"")
    assert [p.name for p in expand_inputs(str(mixed / "*.laz"))] == ["a.laz"]  # the pattern names LAZ only


def test_the_ground_command_exits_2_in_one_line(mixed, tmp_path, capsys):
    from curbside.cli.main import main

    assert main(["ground", str(mixed), str(tmp_path / "out.laz"), "--method", "smrf"]) == 2
    err = capsys.readouterr().err
    assert "b.ply" in err and "Traceback" not in err
    assert not (tmp_path / "out.laz").exists()

"""Where tiles run: local pool, Dask LocalCluster (same bytes), resumable runs, failed and killed tiles."""
from __future__ import annotations

import hashlib
import os
import signal
from dataclasses import dataclass
from pathlib import Path

import pytest

from curbside.pipeline import make_stage, run_tiled
from curbside.pipeline.executor import DaskCluster, LocalPool, SchedulerUnreachable

SMRF = {"cell": 0.5, "window": 3.0, "slope": 0.15, "max_hole": 0.0}  # a 32 m buffer: the eastern tiles start past bad_x


def _hashes(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("tile_*.laz"))}


@dataclass(frozen=True)
class FlakyStage:
    """SMRF, except on tiles whose buffered points all lie east of ``bad_x``: raise, or SIGKILL the worker process
    (once when ``marker`` names a file that does not exist yet, else every time)."""

    inner: object
    bad_x: float
    how: str = "raise"
    marker: str | None = None

    name = "ground.smrf"

    def required_buffer(self):
        return self.inner.required_buffer()

    def reach_reason(self):
        return self.inner.reach_reason()

    def grid_align(self):
        return self.inner.grid_align()

    def describe(self):
        return self.inner.describe()

    @property
    def cell(self):
        return self.inner.cell

    def point_reach(self):  # the wrapped stage's reduced ring, so a fixed re-run counts the same tiles as done
        from curbside.pipeline.run import stage_ring

        ring = stage_ring(self.inner)
        return None if ring is None else ring[0]

    def label(self, cloud, origin):
        if cloud.xyz[:, 0].min() > self.bad_x:  # the eastern column of tiles (their buffer starts past bad_x)
            if self.how == "raise":
                raise RuntimeError("simulated fault")
            if self.marker is None or not os.path.exists(self.marker):
                if self.marker:
                    Path(self.marker).write_text("died once")
                os.kill(os.getpid(), signal.SIGKILL)
        return self.inner.label(cloud, origin)


@dataclass(frozen=True)
class TwoFaults(FlakyStage):
    """Kills its worker every time on the western tile, once on the eastern one (of two 128 m tiles)."""

    def label(self, cloud, origin):
        if cloud.xyz[:, 0].min() < 120_000.0 + 10.0:
            return FlakyStage(self.inner, -1.0, "kill").label(cloud, origin)
        return FlakyStage.label(self, cloud, origin)


def test_rerun_skips_finished_tiles_and_redoes_a_damaged_one(sheets, tmp_path):
    folder, _ = sheets
    stage = make_stage("ground.smrf", SMRF)
    first = run_tiled(folder, stage, tmp_path / "out", tile_size=128.0)
    assert first.done == first.tiles == 2 and first.skipped == 0
    before = _hashes(tmp_path / "out")
    again = run_tiled(folder, stage, tmp_path / "out", tile_size=128.0)
    assert again.done == 0 and again.skipped == first.tiles
    damaged = sorted((tmp_path / "out").glob("tile_*.laz"))[0]
    damaged.write_bytes(damaged.read_bytes()[:-100])  # a truncated output is not 'done'
    third = run_tiled(folder, stage, tmp_path / "out", tile_size=128.0)
    assert third.done == 1 and _hashes(tmp_path / "out") == before
    other = run_tiled(folder, make_stage("ground.smrf", {**SMRF, "slope": 0.3}), tmp_path / "out", tile_size=128.0)
    assert other.skipped == 0  # other parameters: nothing of the old run counts


def test_a_failed_tile_is_reported_with_file_and_bounds_and_the_others_finish(sheets, tmp_path):
    folder, _ = sheets
    x_east = 120_000.0 + 90.0
    stage = FlakyStage(make_stage("ground.smrf", SMRF), bad_x=x_east)
    report = run_tiled(folder, stage, tmp_path / "out.laz", tile_size=64.0)
    assert report.failed and report.done == report.tiles - len(report.failed)
    message = report.failed[0].message()
    assert "tile_0002_0000 [120128.00, 485000.00] - [120192.00, 485064.00]" in message
    assert "sheet_2_0.laz" in message and "simulated fault" in message
    assert not (tmp_path / "out.laz").exists()  # no merged file with a hole in it
    fixed = run_tiled(folder, make_stage("ground.smrf", SMRF), tmp_path / "out.laz", tile_size=64.0)
    assert fixed.done == len(report.failed) and not fixed.failed and (tmp_path / "out.laz").exists()


def test_a_worker_killed_mid_tile_is_retried_or_reported(sheets, tmp_path):
    folder, _ = sheets
    stage = TwoFaults(make_stage("ground.smrf", SMRF), 120_000.0 + 60.0, "kill", str(tmp_path / "died"))
    report = run_tiled(folder, stage, tmp_path / "out", tile_size=128.0, executor=LocalPool(2))
    assert report.tiles == 2 and [f.tile for f in report.failed] == ["tile_0000_0000"]  # always dies: reported
    assert "worker died 2 times" in report.failed[0].message() and "sheet_0_0.laz" in report.failed[0].message()
    assert (tmp_path / "died").exists() and (tmp_path / "out" / "tile_0001_0000.laz").exists()  # died once: retried
    assert report.done == 1


def test_dask_local_cluster_gives_the_same_bytes_as_the_local_pool(sheets, tmp_path):
    distributed = pytest.importorskip("distributed")
    folder, _ = sheets
    from curbside import provenance

    stage = make_stage("ground.smrf", SMRF)
    record = provenance.record(["pipeline", "run", "p.json"], stage.params)  # one record: its time is in the bytes
    run_tiled(folder, stage, tmp_path / "local", tile_size=64.0, provenance=record)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp://",
                                  dashboard_address=None) as cluster:
        report = run_tiled(folder, stage, tmp_path / "dask", tile_size=64.0, scheduler=cluster.scheduler_address,
                           provenance=record)
    assert report.executor.startswith("Dask scheduler tcp://") and not report.failed
    assert _hashes(tmp_path / "dask") == _hashes(tmp_path / "local") and len(_hashes(tmp_path / "local")) == report.tiles


def test_an_unreachable_scheduler_is_a_clear_error():
    pytest.importorskip("distributed")
    with pytest.raises(SchedulerUnreachable, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9 within 2 s"):
        DaskCluster("tcp://127.0.0.1:9", timeout=2)


@pytest.mark.parametrize("address", ["notanaddress", "tcp://host", "tcp://host:port", "tcp://host:0", "http://h:1"])
def test_a_malformed_scheduler_address_is_refused_at_once_in_one_line(address):
    from curbside.errors import ParameterError
    from curbside.pipeline.executor import check_scheduler_address, make_executor

    with pytest.raises(ParameterError, match="not a Dask scheduler address; give tcp://HOST:PORT") as err:
        make_executor(1, address)
    assert "\n" not in str(err.value)
    for good in ("tcp://127.0.0.1:8786", "10.0.0.5:8786", "tls://scheduler.lan:8786", "tcp://[::1]:8786"):
        check_scheduler_address(good)


def test_an_unreachable_scheduler_leaves_no_work_folder(sheets, tmp_path, monkeypatch):
    """The executor is made before the work folder: a refused scheduler leaves OUT.tiles/ uncreated."""
    from curbside.pipeline import run as run_module

    def unreachable(workers, scheduler):
        raise SchedulerUnreachable(f"cannot reach the Dask scheduler at {scheduler}")

    monkeypatch.setattr(run_module, "make_executor", unreachable)
    folder, _ = sheets
    with pytest.raises(SchedulerUnreachable):
        run_tiled(folder, make_stage("ground.smrf", SMRF), tmp_path / "g.laz", tile_size=64.0, scheduler="tcp://127.0.0.1:9")
    assert list(tmp_path.iterdir()) == []


def test_the_ground_command_refuses_a_malformed_scheduler_before_reading(sheets, tmp_path, capsys):
    from curbside.cli.main import main

    folder, _ = sheets
    assert main(["ground", str(folder), str(tmp_path / "g.laz"), "--method", "smrf", "--scheduler", "notanaddress"]) == 2
    err = capsys.readouterr().err
    assert "not a Dask scheduler address" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []

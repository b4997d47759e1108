"""Demo step ``roads``: split the simulated ride of ``demo_simulate`` (or a short new one), evaluate it."""
from __future__ import annotations

from pathlib import Path


def _ride_folder(out_dir: Path, seed: int) -> Path | None:
    ride = out_dir / "ride"
    if (ride / "poses.csv").is_file() and (ride / "velodyne").is_dir():
        return ride
    try:
        from ..simulate.ride import RideParams, simulate_ride  # noqa: F401
        from ..simulate.scene import generate_street
    except ImportError:
        return None
    scene = generate_street(seed, length=60.0)
    simulate_ride(scene, seed, n_frames=60).write(ride)
    return ride


def run_demo(out_dir: Path, seed: int) -> list[str]:
    """The demo's bicycle road mapping (paper 000) step, from ``seed``: writes its products under
    ``out_dir``; returns the lines it reports."""
    from ..evaluation import roads as ev
    from ..roads.ride import run_ride

    out_dir = Path(out_dir)
    ride = _ride_folder(out_dir, seed)
    if ride is None:
        return ["no simulated ride (curbside.simulate.ride not available): roads step skipped"]
    out = out_dir / "roads"
    info = run_ride(ride, out, ride / "poses.csv")
    report = ev.evaluate_ride(out, ride)
    paths = ev.write_report(report, out / "roads_eval")
    lines = [f"{info['frames']} frames of {ride} -> {out}/"]
    lines += ev.summary_lines(report)
    lines.append(f"plots: {info.get('top_view')}, {info.get('sidewalk_width')}, {paths[-1]}")
    return lines

"""Demo step ``smartphone``: a short phone scan and the ALS of the same street, registered and harmonised.

Seed paper 002 end to end on simulated data: markings from the scan's RGB, registration to the
simulator's GNSS control points (their noisy ``gnss_x, gnss_y, gnss_z``, never the true
coordinates), voxel harmonisation with the ALS and the DTM (``curbside harmonise``), then the
scores against the simulator's truth (every point's true national position).
"""
from __future__ import annotations

from pathlib import Path

# A short walk keeps the step quick (under 2 M points). 15 m and 3 passes were chosen so that the
# default demo seed (7) registers: its 10 m walk sees only 4 control points on a repeating dash
# pattern, which registration rightly refuses; other seeds may still be refused (said, not hidden).
WALK = {"length": 15.0, "max_passes": 3}
STREET_LENGTH = 60.0  # m: the ALS flies all of it, so it covers wherever the walk lies


def _simulate(out: Path, seed: int):
    """The phone folder and the ALS tile of one street."""
    from ..simulate.als import simulate_als
    from ..simulate.phone import PhoneParams, simulate_phone
    from ..simulate.scene import generate_street

    scene = generate_street(seed, STREET_LENGTH)
    phone = simulate_phone(scene, seed, PhoneParams(**WALK))
    phone.write(out / "phone")
    als = simulate_als(scene, seed)
    als.write(out / "als")
    return phone, out / "phone", out / "als" / "als.laz"


def _gnss_control(phone_dir: Path, out: Path):
    """The simulator's noisy GNSS control points, written as id,x,y,z for ``harmonise --control``."""
    from ..registration.control import read_control_points, write_control_points

    control = read_control_points(phone_dir / "control_points.csv", columns=("gnss_x", "gnss_y", "gnss_z"))
    return control, write_control_points(control, out / "control_gnss.csv")


def _truth_lines(report: dict, phone_dir: Path, control) -> list[str]:
    """Registration accuracy on every scan point against the simulator's truth."""
    from ..evaluation.registration import score_simulated
    from ..registration import Registration

    registration = Registration.from_json(report["registration"])
    score = score_simulated(registration, phone_dir, control=control)
    c, fit, rigid = score["control"], score["registered"], score["rigid_only"]
    loo_truth = c.get("loo_vs_truth_rmse_3d_m")
    return [f"registration: {c['matched']} of {c['control_points']} control points matched; residual RMSE 3D "
            f"{c['rmse_3d_m']:.3f} m, leave-one-out {c['loo_rmse_3d_m']:.3f} m"
            + (f" ({loo_truth:.3f} m vs the true positions)" if loo_truth is not None else ""),
            f"every point ({score['points']:,}) vs simulator truth: RMSE 3D {fit['rmse_3d_m']:.3f} m drift-corrected "
            f"(z {fit['rmse_z_m']:.3f} m), rigid only {rigid['rmse_3d_m']:.3f} m (z {rigid['rmse_z_m']:.3f} m)"]


def run_demo(out_dir: Path, seed: int) -> list[str]:
    """The demo's smartphone harmonisation (paper 002) step, from ``seed``: writes its products under
    ``out_dir``; returns the lines it reports."""
    import time

    from ..crs import parse_crs
    from ..errors import CurbsideError
    from ..harmonise.pipeline import FileInputs
    from ..harmonise.products import run_harmonise

    out = Path(out_dir) / "smartphone"
    t0 = time.perf_counter()
    phone, phone_dir, als_path = _simulate(out, seed)
    control, control_csv = _gnss_control(phone_dir, out)
    lines = [f"phone walk, seed {seed}: {len(phone.cloud):,} points, {len(control)} GNSS control points; ALS of "
             f"the {STREET_LENGTH:g} m street ({time.perf_counter() - t0:.1f} s) -> {phone_dir}, {als_path}"]
    inputs = FileInputs(phone_dir / "phone.laz", [als_path], [], None, parse_crs(phone.params.crs))
    try:
        report = run_harmonise(inputs, out / "harmonise", control=control_csv)
    except CurbsideError as exc:  # e.g. a repeating marking pattern the few control points cannot resolve
        return lines + [f"harmonise refused this scan: {exc}"]
    m = report.get("markings", {})
    lines.append(f"markings: {m.get('accepted', 0)} accepted, {m.get('rejected', 0)} rejected, "
                 f"{m.get('missing', 0)} missing")
    lines += _truth_lines(report, phone_dir, control)
    c2c = report.get("quality", {}).get("c2c_to_national", {})
    if "mean" in c2c:
        lines.append(f"C2C registered scan -> ALS: mean {c2c['mean']:.3f} m, median {c2c['median']:.3f} m over "
                     f"{c2c['points']:,} sampled points")
    vox = report["voxels"]
    lines.append(f"harmonised: {vox['contested']:,} of {vox['national_voxels']:,} ALS voxels contested")
    lines += [f"output {kind}: {path}" for kind, path in report["outputs"].items() if path]
    return lines

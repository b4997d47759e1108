"""Demo step ``simulate``: a short VLP-16 bicycle ride through a generated street, under OUT/ride."""
from __future__ import annotations

from pathlib import Path

N_FRAMES = 150


def run_demo(out_dir: Path, seed: int) -> list[str]:
    """The demo's simulator step, from ``seed``: writes its products under
    ``out_dir``; returns the lines it reports."""
    import numpy as np

    from .. import classes
    from ..simulate.ride import RideParams, simulate_ride
    from ..simulate.scene import generate_street
    from .simulate import ride_length

    params = RideParams()
    scene = generate_street(seed, ride_length(N_FRAMES, params))
    ride = simulate_ride(scene, seed, params, n_frames=N_FRAMES)
    target = Path(out_dir) / "ride"
    ride.write(target)
    s = scene.summary()
    truth = ride.frame_truth
    with_sidewalk = {side: np.mean([r["sidewalk"] for r in truth if r["side"] == side]) for side in ("left", "right")}
    import json

    doc = json.loads((target / "scene.json").read_text(encoding="utf-8"))
    counts = doc["ride"]["class_counts"]
    top = sorted(counts.items(), key=lambda kv: -kv[1])[:6]
    return [
        f"street: {s['length_m']:.0f} m, road {s['road_width_m']:.1f} m wide, {s['objects']} objects, "
        f"{s['agents']} moving agents, {s['markings']} markings",
        *ride.summary(),
        f"{doc['ride']['points']} labelled points; most common: "
        + ", ".join(f"{classes.name_of(int(c))} {n}" for c, n in top),
        f"sidewalk present in {100 * with_sidewalk['left']:.0f} % of frames on the left, "
        f"{100 * with_sidewalk['right']:.0f} % on the right",
        f"written to {target}/ (velodyne/*.bin, labels/*.label, poses.csv, frame_truth.csv, scene.json, README.md)",
    ]

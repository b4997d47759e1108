"""Demo step ``objects``: classify the objects of a simulated street scan with the shipped model.

The scan is of the street the ``simulate`` step rides (same seed, same length, so the same scene):
its objects lie on the ride's map in the demo's report. (It once scanned a busier street of its own,
generated elsewhere in RD New, and its objects sat 1.4 km from the ride.)
"""
from __future__ import annotations

from pathlib import Path


def run_demo(out_dir: Path, seed: int) -> list[str]:
    """The demo's urban object classification (paper 001) step, from ``seed``: writes its products under
    ``out_dir``; returns the lines it reports."""
    import time

    import numpy as np

    from ..evaluation.objects import point_scores, segmentation_quality
    from ..objects.classify import DEFAULT_CLASSES, class_name, classify_cloud, load_model
    from ..objects.dataset import truth_to_object_class
    from ..objects.inventory import write_products
    from ..simulate.ride import RideParams
    from ..simulate.scan import street_scan
    from ..simulate.scene import generate_street
    from .demo_simulate import N_FRAMES
    from .simulate import ride_length

    out = Path(out_dir) / "objects"
    cloud = street_scan(seed, scene=generate_street(seed, ride_length(N_FRAMES, RideParams())))
    model = load_model()
    t0 = time.perf_counter()
    result = classify_cloud(cloud, model)
    elapsed = time.perf_counter() - t0
    paths = write_products(cloud, result, out, stem=f"street_{seed}")
    counts = dict(zip(*np.unique(result.object_class, return_counts=True))) if result.n_objects else {}
    lines = [f"two-pass scan of the ride's street (seed {seed}, as ride/): {len(cloud):,} points -> "
             f"{result.n_objects} objects in {elapsed:.2f} s: "
             + (", ".join(f"{n} {class_name(c)}" for c, n in sorted(counts.items(), key=lambda kv: -kv[1])) or "none")]
    if "classification" in cloud:
        truth = truth_to_object_class(cloud["classification"])
        scores = point_scores(truth, result.classification, DEFAULT_CLASSES[:-1])
        lines.append("per-point recall vs simulator truth: " + ", ".join(
            f"{k} {v['recall']:.2f}" for k, v in scores.items() if v["truth_points"]))
    if "instance" in cloud:
        q = segmentation_quality(result.instance, cloud["instance"])
        lines.append(f"segmentation: {q['matched']}/{q['truth_objects']} truth objects matched, "
                     f"{q['over_segmented']} over-, {q['under_segmented_predictions']} under-segmented")
    lines += [f"{kind}: {p}" for kind, p in paths.items()]
    return lines

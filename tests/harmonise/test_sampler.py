"""The report's sample of a streamed scan: every k-th point, and no view into the chunks."""
import numpy as np

from curbside.cloud import Cloud
from curbside.harmonise.pipeline import Sampler


def test_the_sample_takes_every_kth_point_across_chunks_and_holds_no_chunk():
    xyz = np.column_stack([np.arange(1000.0), np.zeros(1000), np.zeros(1000)])
    cloud = Cloud(xyz, {"gps_time": np.arange(1000.0), "classification": np.full(1000, 2, np.uint8)})
    sampler = Sampler(expected=1000, budget=100)  # every 10th point
    chunks = [cloud.subset(slice(a, a + 333)) for a in range(0, 1000, 333)]
    for chunk in chunks:
        sampler.add(chunk)
    out = sampler.cloud()
    assert np.array_equal(out.xyz[:, 0], np.arange(0.0, 1000.0, 10.0))
    assert np.array_equal(out["gps_time"], np.arange(0.0, 1000.0, 10.0))
    # a view would keep a whole chunk alive for the rest of the run (memory growing with the scan)
    for part in sampler.parts:
        for chunk in chunks:
            for name in ("gps_time", "classification"):
                assert not np.shares_memory(part[name], chunk[name])

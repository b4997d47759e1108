import datetime

import numpy as np
import pytest

from curbside.errors import CRSError, DataError
from curbside.harmonise import DECISION, SOURCE_ID, SOURCE_INDEX, HarmoniseParams, harmonise, parse_weights
from curbside.harmonise.voxel import VoxelGrid

from .synthetic import national_cloud, scan_cloud


def _contested(scan, national, params):
    """National points whose voxel also holds scan points (brute force, same grid as harmonise)."""
    lo, hi = scan.bounds()
    grid = VoxelGrid(params.voxel_size, tuple(np.round(0.5 * (lo + hi) / params.voxel_size) * params.voxel_size))
    return np.isin(grid.keys(national.xyz), grid.keys(scan.xyz)), np.isin(grid.keys(scan.xyz), grid.keys(national.xyz))


def test_scan_wins_shared_voxels_and_one_source_voxels_stay():
    scan, nat = scan_cloud(), national_cloud()
    params = HarmoniseParams()
    nat_in, scan_in = _contested(scan, nat, params)
    assert nat_in.sum() > 5  # the test needs contested voxels
    r = harmonise(scan, [nat], params)
    out = r.cloud
    src = out[SOURCE_ID]
    assert (src == 0).sum() == len(scan)  # the scan wins every shared voxel: all its points stay
    assert (src == 1).sum() == len(nat) - nat_in.sum()
    kept_nat = np.sort(out[SOURCE_INDEX][src == 1])
    assert np.array_equal(kept_nat, np.flatnonzero(~nat_in))  # exactly the national points in one-source voxels
    won = (src == 0) & (out[DECISION] == 1)
    assert won.sum() == scan_in.sum()
    assert r.voxels["won"][0] == r.voxels["contested"]
    assert out.crs.to_epsg() == 7415


def test_metadata_weight_lets_the_national_tile_win():
    scan, nat = scan_cloud(), national_cloud()
    params = HarmoniseParams()
    nat_in, scan_in = _contested(scan, nat, params)
    out = harmonise(scan, [nat], params, parse_weights("metadata=1")).cloud
    assert (out[SOURCE_ID] == 1).sum() == len(nat)
    assert (out[SOURCE_ID] == 0).sum() == len(scan) - scan_in.sum()


def test_newer_national_wins_with_default_weights():
    scan, nat = scan_cloud(), national_cloud()
    nat.meta.pop("gps_time_type")  # no absolute point times: the dataset date decides
    nat.meta["acquisition_date"] = "2027-01-01"
    params = HarmoniseParams()
    _, scan_in = _contested(scan, nat, params)
    out = harmonise(scan, [nat], params).cloud
    assert (out[SOURCE_ID] == 0).sum() == len(scan) - scan_in.sum()


def test_chunking_does_not_change_the_result():
    scan, nat = scan_cloud(), national_cloud()
    a = harmonise(scan, [nat], HarmoniseParams(chunk_points=1000)).cloud
    b = harmonise(scan, [nat], HarmoniseParams(chunk_points=10_000_000)).cloud
    ka = np.lexsort((a[SOURCE_INDEX], a[SOURCE_ID]))
    kb = np.lexsort((b[SOURCE_INDEX], b[SOURCE_ID]))
    assert np.array_equal(a.xyz[ka], b.xyz[kb]) and np.array_equal(a[DECISION][ka], b[DECISION][kb])


def test_density_matching_thins_the_scan_to_the_national_spacing():
    scan, nat = scan_cloud(), national_cloud()
    r = harmonise(scan, [nat], HarmoniseParams(match_density=True))
    kept = r.cloud.subset(r.cloud[SOURCE_ID] == 0)
    density = len(kept) / 9.0  # a 3 x 3 m patch
    assert 5 < density < 25  # the national density is 12 points/m2 (spacing ~0.29 m)
    assert r.counts[0]["thinned"] == len(scan) - len(kept)


def test_gps_time_becomes_standard_and_table3_is_measured():
    scan, nat = scan_cloud(), national_cloud()
    r = harmonise(scan, [nat])
    assert r.cloud.meta["gps_time_type"] == "standard"
    scan_t = r.cloud["gps_time"][r.cloud[SOURCE_ID] == 0]
    # seconds since 2026-04-21 00:00 UTC become adjusted standard GPS time (GPS seconds - 1e9, 18 leap seconds)
    midnight = datetime.datetime(2026, 4, 21, tzinfo=datetime.timezone.utc).timestamp() - 315_964_800 + 18 - 1e9
    assert scan_t.min() == pytest.approx(midnight, abs=0.01) and scan_t.max() == pytest.approx(midnight + 60, abs=0.01)
    t3 = {row["source"]: row for row in r.table3}
    assert t3["scan"]["points"] == len(scan) and t3["scan"]["area_m2"] == pytest.approx(9.0, abs=7)
    assert t3["national_1"]["mean_2d_density"] == pytest.approx(12.0, rel=0.5)
    assert t3["scan"]["average_spacing"] == pytest.approx(1 / np.sqrt(t3["scan"]["mean_2d_density"]))


def test_bad_inputs_are_one_line_errors():
    scan, nat = scan_cloud(), national_cloud()
    far = national_cloud()
    far.xyz[:, 0] += 5000
    with pytest.raises(DataError, match="does not overlap"):
        harmonise(scan, [far])
    undated = national_cloud(date=None)
    with pytest.raises(DataError, match="--national-date"):
        harmonise(scan, [undated])
    assert len(harmonise(scan, [undated], national_dates=["2023-01-01"]).cloud) > 0
    other = national_cloud()
    other.crs = other.crs.__class__.from_epsg(4326)
    with pytest.raises(CRSError, match="one CRS"):
        harmonise(scan, [other])

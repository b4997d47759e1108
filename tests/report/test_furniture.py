"""Map furniture on the top views: scale bar, north arrow, CRS, a legend entry for every colour."""
from __future__ import annotations

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

from curbside import classes  # noqa: E402
from curbside.report.furniture import (SENSOR_FRAME, add_map_furniture, crs_text, legend_colours,  # noqa: E402
                                       nice_length, true_north_angle)


def test_scale_bar_lengths_are_round():
    assert [nice_length(s) for s in (7.0, 48.0, 120.0, 730.0, 4200.0)] == [1.0, 5.0, 20.0, 100.0, 500.0]


def test_true_north_matches_proj_meridian_convergence():
    from pyproj import Proj, Transformer

    x, y = Transformer.from_crs(4326, 32631, always_xy=True).transform(5.0, 52.0)
    # east of UTM 31's central meridian (3 E) true north lies west of grid north: counter-clockwise
    expected = Proj("EPSG:32631").get_factors(5.0, 52.0).meridian_convergence
    assert true_north_angle("EPSG:32631", x, y) == pytest.approx(expected, abs=0.01)
    assert expected == pytest.approx(2.0 * np.sin(np.radians(52.0)), abs=0.01)
    # RD New's projection centre (Amersfoort): grid and true north agree
    assert true_north_angle("EPSG:28992", 155_000.0, 463_000.0) == pytest.approx(0.0, abs=1e-6)


def _texts(ax) -> list[str]:
    out = [t.get_text() for t in ax.texts]
    for artist in ax.artists:
        for child in artist.findobj(matplotlib.text.Text):
            out.append(child.get_text())
    return out


def test_furniture_says_the_crs_or_the_sensor_frame():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.set_xlim(0, 120)
    ax.set_ylim(0, 80)
    info = add_map_furniture(ax, "EPSG:28992", origin=(121_200.0, 486_900.0))
    texts = _texts(ax)
    assert "20 m" in texts and "N" in texts and "Amersfoort / RD New (EPSG:28992)" in texts
    assert info["scale_m"] == 20.0 and info["north_deg"] == pytest.approx(-0.43, abs=0.05)
    fig2, bx = plt.subplots()
    bx.set_xlim(-40, 40)
    bx.set_ylim(-40, 40)
    info = add_map_furniture(bx, None, frame="sensor")
    assert info["north_deg"] is None and SENSOR_FRAME in _texts(bx) and "north unknown" in _texts(bx)
    assert crs_text(None) .startswith("CRS not stated")
    plt.close(fig)
    plt.close(fig2)


def _drawn_colours(ax) -> set[tuple]:
    """Colours of the data the axes draw (scatter points, lines), rounded to 0.01."""
    from matplotlib.colors import to_rgb

    out = set()
    for coll in ax.collections:
        if len(coll.get_offsets()):
            out |= {tuple(np.round(c[:3], 2)) for c in coll.get_facecolors()}
    for line in ax.get_lines():
        if len(line.get_xdata()):
            out.add(tuple(np.round(to_rgb(line.get_color()), 2)))
    return out


def test_roads_top_view_has_furniture_and_a_legend_entry_per_colour(tmp_path, monkeypatch):
    from curbside.roads import plots

    captured = {}
    original = plots.save_figure

    def keep(fig, path, **savefig):
        captured["ax"] = fig.axes[0]
        captured["texts"] = _texts(fig.axes[0])
        captured["drawn"] = _drawn_colours(fig.axes[0])
        captured["legend"] = legend_colours(fig.axes[0])
        return original(fig, path, **savefig)

    monkeypatch.setattr(plots, "save_figure", keep)
    rng = np.random.default_rng(0)
    xyz = np.c_[rng.uniform(0, 60, 4000), rng.uniform(0, 30, 4000), np.zeros(4000)] + [121_200.0, 486_900.0, 0.0]
    codes = rng.choice([classes.ROAD, classes.SIDEWALK, classes.BUILDING, classes.TREE, classes.POLE], 4000)
    curbs = {"left": [xyz[:10, :2]]}
    path = plots.top_view(xyz, codes, tmp_path / "top.png", curbs, crs="EPSG:28992")
    assert path.is_file()
    assert "Amersfoort / RD New (EPSG:28992)" in captured["texts"] and "N" in captured["texts"]
    assert any(t.endswith(" m") for t in captured["texts"])
    missing = captured["drawn"] - captured["legend"]
    assert not missing, f"colours drawn without a legend entry: {missing}"


def test_trajectories_legend_names_every_class(tmp_path, monkeypatch):
    from types import SimpleNamespace

    import matplotlib.pyplot as plt

    from curbside.tracking import products

    seen = {}
    real_close = plt.close

    def spy(fig=None):
        if fig is not None and fig.axes:
            ax = fig.axes[0]
            seen.update(drawn=_drawn_colours(ax), legend=legend_colours(ax), texts=_texts(ax))
        return real_close(fig)

    monkeypatch.setattr(plt, "close", spy)
    records = [SimpleNamespace(track_id=t, cls=c) for t, c in ((1, "Car"), (1, "Car"), (2, "Cyclist"), (2, "Cyclist"),
                                                               (3, "Van"), (3, "Van"))]
    xy = np.array([[0, 0], [5, 1], [0, 5], [4, 8], [10, 0], [12, 6]], dtype=float)
    products.plot_trajectories(records, xy, tmp_path / "t.png", frame="sensor")
    assert not (seen["drawn"] - seen["legend"]) and len(seen["legend"]) == 3
    assert SENSOR_FRAME in seen["texts"]

"""The objects confusion matrix says what its cells add up to (issue 16: "mean of 5 draws" over
cells that summed to 1,000). Here, not in tests/objects/: the plot's wording is the report's part."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")


def test_title_and_cells_agree(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from curbside.evaluation import objects as ev

    seen = {}
    real_close = plt.close

    def spy(fig=None):
        ax = fig.axes[0]
        seen["title"] = ax.get_title()
        seen["cells"] = [t.get_text() for t in ax.texts]
        return real_close(fig)

    monkeypatch.setattr(plt, "close", spy)
    # 5 draws of 200 test objects, summed (as repeated_paper_experiment does)
    cm = np.array([[380, 20], [30, 570]])
    ev.plot_confusion(cm, ["tree", "wall"], tmp_path / "cm.png", title="bpnn: overall 95.0% (mean of 5 draws of 200 "
                      "test objects)", draws=5)
    assert "1,000 in all (summed over 5 draws of 200)" in seen["title"]
    counts = [int(t.split("\n")[0]) for t in seen["cells"]]
    shares = [t.split("\n")[1] for t in seen["cells"]]
    assert sum(counts) == 1000 and shares == ["95%", "5%", "5%", "95%"]

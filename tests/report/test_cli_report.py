"""``curbside report``: writes the page, says where, refuses what it cannot do with exit 2."""
from __future__ import annotations

import json

from curbside.cli.main import main


def test_report_command_writes_the_page(run_folder, tmp_path, capsys):
    out = tmp_path / "page.html"
    assert main(["report", str(run_folder), "-o", str(out), "--points-3d", "500", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["report_html"] == str(out) and doc["bytes"] == out.stat().st_size > 1_700_000
    assert "curbside report: " in out.read_text(encoding="utf-8")


def test_report_command_refusals(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "-o", str(tmp_path / "page.txt")]) == 2
    assert "name a .html file" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--points-3d", "0"]) == 2

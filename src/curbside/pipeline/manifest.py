"""The run manifest: which tiles of a run are done, with each output's size and SHA-256.

A re-run of the same command (same inputs, stage, parameters and tile plan: the manifest's ``key``)
skips every tile whose output is still there with the recorded size and hash, and runs the rest.
The manifest is rewritten atomically after every finished tile, so a run killed at any moment
resumes from the last tile it finished.  A run with another key in the same folder first removes
the tile files the earlier manifest lists (and nothing else): a folder of tiles then holds this
run's tiles only, never an earlier run's beside them (every input point once).
"""
from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

from ..io.registry import atomic_output

MANIFEST_NAME = "manifest.json"

log = logging.getLogger(__name__)


def run_key(catalog, stage, plan) -> str:
    """A hash of everything that decides the tiles' outputs (inputs by path, size and mtime)."""
    facts = {
        "files": [[f.path, f.size, f.mtime_ns] for f in catalog.files],
        "stage": stage.describe(),
        "plan": [plan.origin, plan.tile_size, plan.buffer],
    }
    if getattr(plan, "ring", None) is not None:  # the same points must feed a resumed run's tiles
        facts["ring"] = list(plan.ring)
    return hashlib.sha256(json.dumps(facts, sort_keys=True, default=str).encode()).hexdigest()


class Manifest:
    """Tiles done so far in one work folder; ``tiles[name]`` = the worker's outcome as a dict."""

    def __init__(self, folder, key: str):
        self.path = Path(folder) / MANIFEST_NAME
        self.key = key
        self.tiles: dict[str, dict] = {}
        self.provenance: dict | None = None
        if self.path.exists():
            try:
                saved = json.loads(self.path.read_text())
            except (OSError, ValueError):
                saved = {}
            if saved.get("key") == key:  # another command's manifest says nothing about this run
                self.tiles = dict(saved.get("tiles", {}))
                self.provenance = saved.get("provenance")
            elif isinstance(saved.get("tiles"), dict):
                self._remove_tiles(saved["tiles"])

    def _remove_tiles(self, tiles: dict) -> None:
        """Remove an earlier run's tile outputs (``<name>.laz`` and a vector stage's ``<name>.features.json``,
        as its manifest names them) and then its manifest, so none of them is taken for this run's; a name
        that is not a plain file name is left alone."""
        folder = self.path.parent
        removed = 0
        for name in tiles:
            if not isinstance(name, str) or not name or Path(name).name != name or name.startswith("."):
                continue
            for target in (folder / f"{name}.laz", folder / f"{name}.features.json"):
                if target.is_file():
                    target.unlink()
                    removed += target.suffix == ".laz"
        self.path.unlink(missing_ok=True)  # a run killed next must not name files that are gone
        if removed:
            log.info("%s: removed %d tiles of an earlier run with other inputs or settings", folder, removed)

    def ensure_provenance(self, record: dict) -> None:
        """Keep the first run's provenance record: a resumed run stamps its tiles with the same one."""
        if self.provenance is None:
            # in the key order the manifest stores it, so the first run stamps what a resumed run reads back
            self.provenance = json.loads(json.dumps(record, sort_keys=True, default=str))
            self.save()

    def is_done(self, name: str, output: Path) -> bool:
        """The tile finished before and its output is whole (same size and hash), or it was empty."""
        from .worker import file_digest

        entry = self.tiles.get(name)
        if entry is None:
            return False
        if entry["points"] == 0:
            return True
        return output.exists() and output.stat().st_size == entry["size"] and file_digest(output) == entry["sha256"]

    def record(self, name: str, outcome: dict) -> None:
        """Store tile ``name``'s ``outcome`` and save the manifest at once (so an interrupted run resumes)."""
        self.tiles[name] = outcome
        self.save()

    def save(self) -> None:
        """Write the manifest (key, provenance, tiles) as JSON, atomically."""
        with atomic_output(self.path) as tmp:
            Path(tmp).write_text(json.dumps({"key": self.key, "provenance": self.provenance, "tiles": self.tiles}, indent=1, sort_keys=True))

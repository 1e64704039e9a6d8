"""``manifest.json`` of a ``run --bags`` job: its settings, and per bag its output, status and
finished parts. Rewritten atomically after every finished task, so after a crash or Ctrl-C
it says exactly which outputs are complete; a resumed job skips those.

Schema ``edgeseg-cluster-run/1``::

    {"schema": ..., "settings": RunSettings.to_dict(),
     "bags": {"/abs/in.bag": {"output": "/abs/out/in_edgeseg.bag", "status": "done" | "failed"
              | "pending", "frames": N, "error": str | null,
              "parts": {"0": TaskReport.to_dict(), ...}}}}
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write_text
from edgeseg.errors import InputError

SCHEMA = "edgeseg-cluster-run/1"
MANIFEST = "manifest.json"


class Manifest:
    """The manifest in ``out_dir`` for the job with ``settings`` (plain data). An existing one
    is resumed when its settings are the same; other settings are an error (a job's outputs
    must come from one model and one configuration) unless ``fresh``."""

    def __init__(self, out_dir: Path, settings: dict[str, Any], *, fresh: bool = False) -> None:
        self.path = out_dir / MANIFEST
        self.data: dict[str, Any] = {"schema": SCHEMA, "settings": settings, "bags": {}}
        if self.path.exists() and not fresh:
            try:
                old = json.loads(self.path.read_text())
            except (OSError, json.JSONDecodeError) as err:
                raise InputError(f"{self.path}: expected a job manifest, got unreadable JSON "
                                 f"({err}); pass --overwrite to start the job afresh") from None
            if old.get("schema") != SCHEMA or old.get("settings") != settings:
                changed = sorted(k for k in set(settings) | set(old.get("settings", {}))
                                 if settings.get(k) != old.get("settings", {}).get(k))
                raise InputError(f"--out: expected the settings of the job in {self.path} to "
                                 f"resume it, got different {', '.join(changed) or 'schema'} "
                                 "(use another --out, or --overwrite to redo every bag)")
            self.data = old

    def bag(self, bag: Path, output: Path) -> dict[str, Any]:
        """The entry of ``bag`` (created pending)."""
        entry = self.data["bags"].setdefault(str(bag), {"output": str(output), "status":
                                                        "pending", "frames": 0, "error": None,
                                                        "parts": {}})
        entry["output"] = str(output)
        return entry

    def is_done(self, bag: Path) -> bool:
        """True when ``bag`` finished and its output is still there."""
        entry = self.data["bags"].get(str(bag))
        return bool(entry and entry["status"] == "done" and Path(entry["output"]).exists())

    def done_parts(self, bag: Path) -> dict[int, dict[str, Any]]:
        """Finished parts of ``bag`` whose part outputs are still there: index → report."""
        entry = self.data["bags"].get(str(bag), {})
        return {int(i): r for i, r in entry.get("parts", {}).items()
                if r["status"] == "done" and r.get("summary")
                and Path(r["summary"]["out"]).exists()}

    def save(self) -> Path:
        """Write it (atomically)."""
        return atomic_write_text(self.path, json.dumps(self.data, indent=2) + "\n")

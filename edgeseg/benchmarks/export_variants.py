"""The export benchmark: several networks through ``edgeseg export``'s variants in one run,
one table of size, accuracy and latency (docs/export.md).

Each network gets its own export folder and manifest (``edgeseg.export.variants``); this
joins the manifests into one JSON + Markdown table with ratios against each network's FP32
graph, so every number of the table comes from the same process on the same machine.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write_text
from edgeseg.export.variants import ExportOptions, export_folder


def benchmark_networks(networks: dict[str, tuple[Path, ExportOptions]], out_dir: str | Path, *,
                       overwrite: bool = False) -> dict[str, Any]:
    """Export every ``name → (checkpoint, options)`` into ``out_dir/name/`` and write
    ``out_dir/export_benchmark.json`` + ``.md``; returns the table dict."""
    out_dir = Path(out_dir)
    table: dict[str, Any] = {"networks": {}}
    for name, (checkpoint, options) in networks.items():
        manifest = export_folder(checkpoint, out_dir / name, options, overwrite=overwrite)
        table["networks"][name] = manifest
    atomic_write_text(out_dir / "export_benchmark.json", json.dumps(table, indent=2, sort_keys=True))
    atomic_write_text(out_dir / "export_benchmark.md", benchmark_markdown(table))
    return table


def _fmt(value: Any, spec: str) -> str:
    return "–" if value is None or isinstance(value, str) else format(value, spec)


def benchmark_markdown(table: dict[str, Any]) -> str:
    """One row per (network, variant): size and ratio to FP32, mIU and its change, person and
    pallet IU, GMACs, ORT and OpenVINO latency and speed-up at each size."""
    lines = []
    for name, manifest in table["networks"].items():
        ctx = manifest["context"]
        sizes = [f"{w}x{h}" for w, h in ctx["latency_sizes"]]
        rows = {r["variant"]: r for r in manifest["variants"]}
        base = rows["fp32"]
        lines += [f"## {name}: `{ctx['checkpoint']}`", "",
                  f"Scores: {ctx['metrics_split']}. Latency: median of {ctx['repeats']}, batch 1, "
                  f"{ctx['threads']} thread(s), {ctx['machine']}.", ""]
        head = ["variant", "MB", "x smaller", "mIU", "Δ mIU pts", "person IU", "pallet IU", "GMACs"]
        for s in sizes:
            head += [f"ORT ms {s}", f"ORT speed-up {s}", f"OpenVINO ms {s}"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        base_miu = (base.get("metrics") or {}).get("mIU")
        for variant, row in rows.items():
            metrics = row.get("metrics") or {}
            miu = metrics.get("mIU")
            delta = None if miu is None or base_miu is None else 100 * (miu - base_miu)
            iu = metrics.get("IU", {})
            cells = [variant, f"{row['bytes'] / 1e6:.2f}", f"{base['bytes'] / row['bytes']:.1f}",
                     _fmt(miu, ".3f"), _fmt(delta, "+.1f"), _fmt(iu.get("person"), ".3f"),
                     _fmt(iu.get("pallet"), ".3f"), f"{row['macs'] / 1e9:.2f}"]
            for s in sizes:
                ort = row["latency_ms"]["ort"].get(s)
                ref = base["latency_ms"]["ort"].get(s)
                cells += [_fmt(ort, ".1f"), _fmt(None if not ort else ref / ort, ".2f"),
                          _fmt(row["latency_ms"]["openvino"].get(s), ".1f")]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)

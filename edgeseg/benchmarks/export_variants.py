"""The export benchmark: several networks through ``edgeseg export``'s variants in one run,
one table of size, accuracy and latency (docs/export.md).

Each network gets its own export folder and manifest (``edgeseg.export.variants``); then the
latency of every graph of every network is measured again in one interleaved pass
(``remeasure_latency``), so load changes on a shared machine hit all rows alike, and the
manifests are joined into one JSON + Markdown table with ratios against each network's FP32
graph.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write_text
from edgeseg.export.manifest import MANIFEST_JSON, write_manifest
from edgeseg.export.measure import interleaved_latency
from edgeseg.export.variants import ExportOptions, annotate_tradeoffs, export_folder


def benchmark_networks(networks: dict[str, tuple[Path, ExportOptions]], out_dir: str | Path, *,
                       overwrite: bool = False) -> dict[str, Any]:
    """Export every ``name → (checkpoint, options)`` into ``out_dir/name/`` and write
    ``out_dir/export_benchmark.json`` + ``.md``; returns the table dict."""
    out_dir = Path(out_dir)
    threads = repeats = 0
    for name, (checkpoint, options) in networks.items():
        export_folder(checkpoint, out_dir / name, options, overwrite=overwrite)
        threads, repeats = options.threads, options.repeats
    return remeasure_latency(out_dir, tuple(networks), threads=threads, repeats=repeats)


def remeasure_latency(out_dir: str | Path, names: tuple[str, ...], *, threads: int = 1,
                      repeats: int = 3, openvino: bool = True) -> dict[str, Any]:
    """Measure the latency of every graph of the export folders ``out_dir/<name>/`` in one
    interleaved pass (all networks, all variants), rewrite their manifests and the joint
    table ``out_dir/export_benchmark.json`` + ``.md``; returns the table."""
    out_dir = Path(out_dir)
    manifests = {n: json.loads((out_dir / n / MANIFEST_JSON).read_text()) for n in names}
    sizes = tuple(tuple(s) for s in manifests[names[0]]["context"]["latency_sizes"])
    paths = {f"{n}/{row['variant']}": out_dir / n / row["file"]
             for n, m in manifests.items() for row in m["variants"]}
    latency = interleaved_latency(paths, sizes, threads=threads, repeats=repeats, openvino=openvino)
    for n, manifest in manifests.items():
        for row in manifest["variants"]:
            row["latency_ms"] = latency[f"{n}/{row['variant']}"]
        manifest["context"]["latency_method"] = (
            f"one interleaved pass over the {len(paths)} graphs of {', '.join(names)}, median of "
            f"{repeats} after a warm-up")
        manifest["context"]["threads"], manifest["context"]["repeats"] = threads, repeats
        annotate_tradeoffs(manifest)
        write_manifest(out_dir / n, manifest)
    table = {"networks": manifests}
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
                  f"Scores: {ctx['metrics_split']}. Latency: batch 1, {ctx['threads']} thread(s), "
                  f"{ctx.get('latency_method', '')}; {ctx['machine']}.", ""]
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

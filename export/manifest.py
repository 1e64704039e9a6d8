"""The per-folder manifest of an export: ``manifest.json`` and ``manifest.md``.

One row per graph: variant, parameters, parent, MACs, file and gzip size, sparsity, parity
against the parent on real frames, scores on a named split, latency at each measured size in
ONNX Runtime and OpenVINO, OpenCV DNN compatibility. Written atomically, last, so a folder
with a manifest is a complete export.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write_text

MANIFEST_JSON, MANIFEST_MD = "manifest.json", "manifest.md"


def _mb(value: int | None) -> str:
    return "–" if value is None else f"{value / 1e6:.2f}"


def _num(value: Any, fmt: str = ".3f") -> str:
    if value is None:
        return "–"
    if isinstance(value, str):
        return value
    return format(value, fmt)


def manifest_markdown(manifest: dict[str, Any]) -> str:
    """The Markdown view of a manifest dict."""
    ctx = manifest["context"]
    sizes = [f"{w}x{h}" for w, h in ctx["latency_sizes"]]
    lines = [f"# Export of `{ctx['checkpoint']}`", "",
             f"Profile `{ctx['profile']}`; scores on {ctx['metrics_split']}; parity on "
             f"{ctx['parity_frames']}; latency: batch 1, {ctx['threads']} thread(s), "
             f"{ctx.get('latency_method', '')}, {ctx['machine']}. Command: `{ctx['command']}`.", ""]
    head = ["variant", "file MB", "gzip MB", "params M", "GMACs", "sparsity", "vs parent |Δ|",
            "vs parent argmax", "mIU", "person IU", "pallet IU"]
    head += [f"ORT ms {s}" for s in sizes] + [f"OpenVINO ms {s}" for s in sizes] + ["OpenCV DNN"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in manifest["variants"]:
        metrics = row.get("metrics") or {}
        iu = metrics.get("IU", {})
        parity = row.get("parity_vs_parent") or {}
        cv = row.get("opencv") or {}
        cv_text = ("–" if not cv else "loads, max |Δ| vs ORT " + _num(cv.get("max_abs_diff_vs_ort"), ".1e")
                   if cv.get("loads") else "fails: " + (", ".join(cv.get("missing_ops", [])) or
                                                        cv.get("error", "?")))
        cells = [row["variant"], _mb(row["bytes"]), _mb(row["gzip_bytes"]),
                 _num(row["parameters_stored"] / 1e6, ".2f"), _num(row["macs"] / 1e9, ".2f"),
                 _num(row.get("sparsity")), _num(parity.get("max_abs_diff"), ".2e"),
                 _num(parity.get("argmax_agreement"), ".4f"), _num(metrics.get("mIU")),
                 _num(iu.get("person")), _num(iu.get("pallet"))]
        cells += [_num(row["latency_ms"]["ort"].get(s), ".1f") for s in sizes]
        cells += [_num(row["latency_ms"]["openvino"].get(s), ".1f") for s in sizes]
        cells.append(cv_text)
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for row in manifest["variants"]:
        notes = row.get("notes", [])
        params = json.dumps(row["parameters"], sort_keys=True)
        lines.append(f"- **{row['variant']}** (`{row['file']}`, parent {row['parent'] or 'checkpoint'}): "
                     f"{params}" + ("; " + "; ".join(notes) if notes else ""))
    simp = manifest.get("simplification")
    if simp and "latency_ms_before" in simp:
        lines += ["", f"Simplification (onnxslim) of the FP32 graph: {simp['nodes_before']} → "
                      f"{simp['nodes_after']} nodes; ORT latency at {simp['size']} "
                      f"{simp['latency_ms_before']:.1f} → {simp['latency_ms_after']:.1f} ms."]
    return "\n".join(lines) + "\n"


def write_manifest(folder: str | Path, manifest: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``manifest.json`` and ``manifest.md`` into ``folder`` atomically."""
    folder = Path(folder)
    md = atomic_write_text(folder / MANIFEST_MD, manifest_markdown(manifest))
    js = atomic_write_text(folder / MANIFEST_JSON, json.dumps(manifest, indent=2, sort_keys=True))
    return js, md

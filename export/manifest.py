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
    data = "; ".join(f"--{k.replace('_', '-')}: `{v}`" for k, v in ctx.get("data", {}).items())
    env = ctx.get("environment", {})
    load = ctx.get("load_average")
    lines = [f"# Export of {ctx['checkpoint']}", "",
             f"Profile `{ctx['profile']}`; scores on {ctx['metrics_split']}; parity on "
             f"{ctx['parity_frames']}; latency: batch 1, {ctx['threads']} thread(s), "
             f"{ctx.get('latency_method', '')}, {ctx['machine']}"
             + (f", CPU flags {' '.join(env.get('cpu_flags', []))}" if env.get("cpu_flags") else "")
             + (f", load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}" if load else "")
             + f". Command: `{ctx['command']}`." + (f" Data: {data}." if data else ""), ""]
    head = ["variant", "file MB", "gzip MB", "params M", "GMACs", "sparsity", "vs parent |Δ|",
            "vs parent argmax", "mIU", "person IU", "pallet IU"]
    head += [f"ORT ms {s}" for s in sizes] + [f"OpenVINO ms {s}" for s in sizes] + ["Pareto", "OpenCV DNN"]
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
        front = [f"{engine} {size}" for engine, by_size in (row.get("pareto") or {}).items()
                 for size, flag in by_size.items() if flag]
        cells.append(", ".join(front) or "–")
        cells.append(cv_text)
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for row in manifest["variants"]:
        notes = row.get("notes", [])
        params = json.dumps(row["parameters"], sort_keys=True)
        lines.append(f"- **{row['variant']}** (`{row['file']}`, parent {row['parent'] or 'checkpoint'}): "
                     f"{params}" + ("; " + "; ".join(notes) if notes else ""))
    lines += _time_vs_macs_lines(manifest, sizes) + _finetune_lines(manifest)
    simp = manifest.get("simplification")
    if simp and "latency_ms_before" in simp:
        lines += ["", f"Simplification (onnxslim) of the FP32 graph: {simp['nodes_before']} → "
                      f"{simp['nodes_after']} nodes; ORT latency at {simp['size']} "
                      f"{simp['latency_ms_before']:.1f} → {simp['latency_ms_after']:.1f} ms."]
    return "\n".join(lines) + "\n"


def _time_vs_macs_lines(manifest: dict[str, Any], sizes: list[str]) -> list[str]:
    table = manifest.get("time_vs_macs") or {}
    if not table:
        return []
    head = ["variant", "vs", "MAC ratio"] + [f"{e} speed-up {s}" for e in ("ORT", "OpenVINO") for s in sizes]
    head += [f"{e} time/MAC {s}" for e in ("ORT", "OpenVINO") for s in sizes]
    lines = ["", "Time against MACs (speed-up over the dense graph of the same precision; time/MAC = "
                 "speed-up / MAC ratio, 1 = time fell as much as the MACs):", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, entry in table.items():
        cells = [name, entry["reference"], _num(entry["mac_ratio"], ".2f")]
        for key in ("speedup", "follows"):
            for engine in ("ort", "openvino"):
                cells += [_num(entry[key].get(engine, {}).get(s), ".2f") for s in sizes]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _finetune_lines(manifest: dict[str, Any]) -> list[str]:
    lines = []
    for row in manifest["variants"]:
        runs = row.get("finetune")
        if not runs:
            continue
        for k, run in enumerate(runs if isinstance(runs, list) else [runs]):
            curve = run.get("curve") or []
            points = ", ".join(f"{c['step']}: {c['val_loss']:.3f}" for c in curve)
            kd = run.get("distillation")
            teacher = ("label loss only" if not kd else
                       f"distilled (weight {kd['weight']:g}, T {kd['temperature']:g})")
            label = row["variant"] + (f" round {k + 1}" if isinstance(runs, list) and len(runs) > 1 else "")
            lines.append(f"- fine-tuning **{label}**: {run['steps_run']} steps ({run['stop_reason']}), "
                         f"{teacher}; validation loss by step: {points or '–'}"
                         + (f"; best at step {run['best_step']}" if run.get("best_step") else ""))
    return ["", "Fine-tuning curves:", ""] + lines if lines else []


def write_manifest(folder: str | Path, manifest: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``manifest.json``, ``manifest.md`` and ``pareto.png`` (mIU against ORT latency
    at the first size; needs matplotlib and scores) into ``folder`` atomically."""
    from edgeseg.export.pareto import write_pareto_plot

    folder = Path(folder)
    ctx = manifest["context"]
    if ctx.get("latency_sizes"):
        width, height = ctx["latency_sizes"][0]
        write_pareto_plot(manifest["variants"], folder / "pareto.png", engine="ort",
                          size=f"{width}x{height}",
                          title=f"{ctx['profile']}: mIU against ONNX Runtime latency, "
                                f"{ctx['threads']} thread(s)")
    md = atomic_write_text(folder / MANIFEST_MD, manifest_markdown(manifest))
    js = atomic_write_text(folder / MANIFEST_JSON, json.dumps(manifest, indent=2, sort_keys=True))
    return js, md

"""Which filter-count multiple the engines' kernels like: structured pruning of one checkpoint
at one ratio with the kept counts rounded to each multiple (1 = no rounding), FP32 and INT8,
all graphs timed in one interleaved pass in ONNX Runtime and OpenVINO; time against MACs per
graph. No fine-tuning: speed depends on the shapes, not the weights.

``python -m edgeseg.export.channel_bench CKPT DATA OUT [--ratio 0.3] [--multiples 1,8,16,32]``
writes ``OUT/channel_multiples.json`` + ``.md`` (versions, CPU flags, threads, load average).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write_text


def measure_channel_multiples(checkpoint: str | Path, data_dir: str | Path, out_dir: str | Path, *,
                              ratio: float = 0.3, multiples: tuple[int, ...] = (1, 8, 16, 32),
                              size: tuple[int, int] = (320, 180), threads: int = 1, repeats: int = 7,
                              crf: str = "stage", calib_frames: int = 16,
                              min_filters: int = 0) -> dict[str, Any]:
    """Export fp32 + int8 and structured(ratio, multiple m) + int8 for every m, time them all
    interleaved; returns and writes the table."""
    import onnx

    from edgeseg.compress.int8 import quantize_int8
    from edgeseg.compress.structured import fcn_macs, filter_counts, prune_filters
    from edgeseg.export.measure import interleaved_latency
    from edgeseg.export.onnx_graph import export_onnx
    from edgeseg.export.parity import load_net_frames
    from edgeseg.export.sources import checkpoint_name, dataset_command
    from edgeseg.reports.report import cpu_flags, environment_info
    from edgeseg.train.checkpoint import load_trained_net

    net, profile, _ = load_trained_net(checkpoint)
    frames = load_net_frames(data_dir, profile, split=profile.train.val_split, max_frames=2)
    calib = load_net_frames(data_dir, profile, split=profile.train.train_split, max_frames=calib_frames)
    width, height = size
    nets = {"fp32": net}
    for m in multiples:
        nets[f"structured m{m}"] = prune_filters(copy.deepcopy(net), ratio, channel_multiple=m,
                                                 min_filters=min_filters)
    rows: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="edgeseg-channels-") as tmp:
        paths = {}
        for name, one in nets.items():
            path = Path(tmp) / f"{name.replace(' ', '_')}.onnx"
            export_onnx(one, profile, path, verify=True, frames=frames, simplify=True, crf=crf)
            paths[name] = path
            quantized = quantize_int8(onnx.load(str(path)), calib)
            paths[f"{name}+int8"] = Path(tmp) / f"{name.replace(' ', '_')}_int8.onnx"
            paths[f"{name}+int8"].write_bytes(quantized.SerializeToString())
            macs = fcn_macs(one, height, width)
            counts = filter_counts(one)
            for key in (name, f"{name}+int8"):
                rows[key] = {"macs": macs, "filters": counts}
        latency = interleaved_latency(paths, (size,), threads=threads, repeats=repeats)
    key = f"{width}x{height}"
    for name, row in rows.items():
        row["latency_ms"] = {e: latency[name][e][key] for e in ("ort", "openvino")}
        ref = rows["fp32+int8" if name.endswith("+int8") else "fp32"]
        row["mac_ratio"] = ref["macs"] / row["macs"]
        row["speedup"] = {e: (ref["latency_ms"][e] / row["latency_ms"][e]
                              if isinstance(row["latency_ms"][e], float) else None)
                          for e in ("ort", "openvino")}
        row["time_per_mac"] = {e: (v / row["mac_ratio"] if v else None) for e, v in row["speedup"].items()}
    report = {"checkpoint": checkpoint_name(checkpoint, profile.name), "data": dataset_command(data_dir),
              "ratio": ratio, "min_filters": min_filters, "multiples": list(multiples), "size": key,
              "threads": threads,
              "repeats": repeats, "crf": crf, "environment": {**environment_info(), "cpu_flags": sorted(
                  f for f in cpu_flags() if f.startswith(("avx", "amx", "fma", "vnni")))},
              "load_average": [round(v, 2) for v in os.getloadavg()], "rows": rows}
    out_dir = Path(out_dir)
    atomic_write_text(out_dir / "channel_multiples.json", json.dumps(report, indent=2))
    atomic_write_text(out_dir / "channel_multiples.md", channel_markdown(report))
    return report


def channel_markdown(report: dict[str, Any]) -> str:
    """The table: GMACs, ms and speed-up per engine, time/MAC (speed-up / MAC ratio)."""
    def f(v: Any, spec: str) -> str:
        return format(v, spec) if isinstance(v, (int, float)) else str(v)

    env = report["environment"]
    floor = report.get("min_filters", 0)
    lines = [f"# Structured pruning {report['ratio']:g}: filter counts rounded to multiples"
             + (f", layers of at most {floor} filters left whole" if floor else ""), "",
             f"{report['checkpoint']}; parity/calibration data `{report['data']}`; CRF {report['crf']}; "
             f"{report['size']}, batch 1, {report['threads']} thread(s), one interleaved pass, median of "
             f"{report['repeats']}; {env.get('cpu')}, flags {' '.join(env['cpu_flags'])}; load average "
             f"{' '.join(str(v) for v in report['load_average'])}; onnxruntime {env.get('onnxruntime')}.", "",
             "| graph | GMACs | MAC ratio | ORT ms | ORT speed-up | ORT time/MAC | OpenVINO ms | "
             "OpenVINO speed-up | OpenVINO time/MAC |", "|---|---|---|---|---|---|---|---|---|"]
    for name, row in report["rows"].items():
        lines.append("| " + " | ".join([
            name, f(row["macs"] / 1e9, ".3f"), f(row["mac_ratio"], ".2f"),
            f(row["latency_ms"]["ort"], ".1f"), f(row["speedup"]["ort"], ".2f"),
            f(row["time_per_mac"]["ort"], ".2f"), f(row["latency_ms"]["openvino"], ".1f"),
            f(row["speedup"]["openvino"], ".2f"), f(row["time_per_mac"]["openvino"], ".2f")]) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("data", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--ratio", type=float, default=0.3)
    parser.add_argument("--multiples", default="1,8,16,32")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--crf", default="stage", choices=("stage", "graph", "none"))
    parser.add_argument("--min-filters", type=int, default=0,
                        help="leave convolutions with at most this many filters whole (0: none)")
    args = parser.parse_args(argv)
    report = measure_channel_multiples(args.checkpoint, args.data, args.out, ratio=args.ratio,
                                       multiples=tuple(int(m) for m in args.multiples.split(",")),
                                       threads=args.threads, repeats=args.repeats, crf=args.crf,
                                       min_filters=args.min_filters)
    print(channel_markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

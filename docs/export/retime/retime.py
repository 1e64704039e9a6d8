"""Re-time an export folder's graphs with the exporter's two speed changes of 2026-12-20,
without fine-tuning again: the score upsamplers as Conv + DepthToSpace
(``edgeseg.export.subpixel``) and INT8 with the first layer FP32 (``compress.int8``).

    python docs/export/retime/retime.py EXPORT_DIR CALIB_DATA OUT_DIR [--repeats N]

OUT_DIR gets retime.json and retime.md (the new graphs are written to a temporary folder).
EXPORT_DIR: an ``edgeseg export`` folder with fp32.onnx, structured.onnx, int8.onnx and
structured+int8.onnx (and its manifest.json for the MACs). The FP32 graphs are rewritten
(exact: the script checks their scores against the originals on the calibration frames) and
quantised again with 32 calibration frames of CALIB_DATA's train split (static min/max, no
QAT: a timing comparison, the accuracy is reported on the test split for the record). All
eight graphs, old and new, are measured in one interleaved pass (ONNX Runtime and OpenVINO,
1 thread, 320x180) and time against MACs printed for both.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import onnx

from edgeseg.compress.int8 import quantize_int8
from edgeseg.export.measure import interleaved_latency, split_scores
from edgeseg.export.parity import compare_scores, load_net_frames, onnx_scores, ort_session
from edgeseg.export.subpixel import rewrite_conv_transposes
from edgeseg.reports.report import cpu_flags
from edgeseg.runtime.model_file import read_pipeline_metadata


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("export_dir", type=Path)
    parser.add_argument("calib", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="retime-") as graphs:
        return retime(args.export_dir, args.calib, args.out, Path(graphs), args.repeats)


def retime(src: Path, calib_dir: Path, report: Path, out: Path, repeats: int) -> int:
    """Rewrite and quantise into ``out``, measure, write the report into ``report``."""
    manifest = json.loads((src / "manifest.json").read_text())
    macs = {row["variant"]: row["macs"] for row in manifest["variants"]}
    meta = read_pipeline_metadata(src / "fp32.onnx")
    calib = load_net_frames(calib_dir, meta.profile, split="train", max_frames=32)
    test = load_net_frames(calib_dir, meta.profile, split="test", max_frames=40)
    paths = {f"{n} (as exported)": src / f"{n}.onnx"
             for n in ("fp32", "structured", "int8", "structured+int8")}
    # named by the commands that made them, as the manifests do, not by this machine's folders
    record: dict = {"export_command": manifest["context"]["command"],
                    "calibration": f"{len(calib)} train frames of the export's --calib data",
                    "data": manifest["context"]["data"], "rewrite_parity": {}, "scores_test": {}}
    for base in ("fp32", "structured"):
        rewritten, count = rewrite_conv_transposes(onnx.load(str(src / f"{base}.onnx")))
        onnx.save(rewritten, out / f"{base}.onnx")
        parity = compare_scores(onnx_scores(ort_session(out / f"{base}.onnx"), calib[:4]),
                                onnx_scores(ort_session(src / f"{base}.onnx"), calib[:4]), "as exported")
        record["rewrite_parity"][base] = {"rewritten": count, "max_abs_diff": parity.max_abs_diff,
                                          "argmax_agreement": parity.argmax_agreement}
        name = "int8" if base == "fp32" else "structured+int8"
        onnx.save(quantize_int8(rewritten, calib), out / f"{name}.onnx")
        paths[f"{base} (new)"] = out / f"{base}.onnx"
        paths[f"{name} (new)"] = out / f"{name}.onnx"
    for name, path in paths.items():
        if "int8" in name:
            record["scores_test"][name] = split_scores(path, test, meta.class_names,
                                                        meta.profile.classes.ignore_index)
    load_before = os.getloadavg()
    latency = interleaved_latency(paths, ((320, 180),), threads=1, repeats=repeats)
    record.update(load_before=load_before, load_after=os.getloadavg(), repeats=repeats,
                  cpu_flags=sorted(f for f in cpu_flags() if f.startswith(("avx", "fma", "amx"))),
                  latency_ms=latency)
    lines = ["| graphs | engine | parent ms | child ms | speed-up | MAC ratio | time/MAC |",
             "|---|---|---:|---:|---:|---:|---:|"]
    ratios = {}
    for tag in ("as exported", "new"):
        for parent, child, mp, mc in (("fp32", "structured", "fp32", "structured"),
                                      ("int8", "structured+int8", "int8", "structured+int8")):
            for engine in ("ort", "openvino"):
                a = latency[f"{parent} ({tag})"][engine]["320x180"]
                b = latency[f"{child} ({tag})"][engine]["320x180"]
                speed, mac = a / b, macs[mp] / macs[mc]
                ratios[f"{child} vs {parent} ({tag}), {engine}"] = speed / mac
                lines.append(f"| {child} vs {parent} ({tag}) | {engine} | {a:.2f} | {b:.2f} | "
                             f"{speed:.2f} | {mac:.2f} | {speed / mac:.2f} |")
    record["time_vs_macs"] = ratios
    (report / "retime.json").write_text(json.dumps(record, indent=1))
    (report / "retime.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps({k: record[k] for k in ("rewrite_parity", "load_before", "load_after")}, indent=1))
    for k, v in record["scores_test"].items():
        print(k, f"mIU {v['mIU']:.3f} person {v['IU']['person']:.3f} pallet {v['IU']['pallet']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

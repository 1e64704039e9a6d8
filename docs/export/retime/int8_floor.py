"""INT8 with the thin convolutions FP32: which input-channel floor makes INT8 fastest?

python docs/export/retime/int8_floor.py EXPORT_DIR CALIB_DATA OUT [--repeats N] [--floors 8,17,33]
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import onnx

import edgeseg.compress.int8 as int8
from edgeseg.export.measure import interleaved_latency, split_scores
from edgeseg.export.parity import load_net_frames
from edgeseg.runtime.model_file import read_pipeline_metadata

ap = argparse.ArgumentParser()
ap.add_argument("src", type=Path)
ap.add_argument("calib", type=Path)
ap.add_argument("out", type=Path)
ap.add_argument("--repeats", type=int, default=15)
ap.add_argument("--floors", default="8,17,33")
a = ap.parse_args()
a.out.mkdir(parents=True, exist_ok=True)
manifest = json.loads((a.src / "manifest.json").read_text())
macs = {row["variant"]: row["macs"] for row in manifest["variants"]}
meta = read_pipeline_metadata(a.src / "fp32.onnx")
calib = load_net_frames(a.calib, meta.profile, split="train", max_frames=32)
test = load_net_frames(a.calib, meta.profile, split="val", max_frames=40)
paths = {"fp32": a.src / "fp32.onnx", "structured": a.src / "structured.onnx"}
floors = [int(f) for f in a.floors.split(",")]
for floor in floors:
    int8.MIN_INT8_INPUT_CHANNELS = floor
    for base, name in (("fp32", "int8"), ("structured", "structured+int8")):
        model = onnx.load(str(paths[base]))
        print(floor, name, "FP32 convs:", int8.fp32_convs(model))
        path = a.out / f"{name}_floor{floor}.onnx"
        onnx.save(int8.quantize_int8(model, calib), path)
        paths[f"{name} floor {floor}"] = path
scores = {n: split_scores(p, test, meta.class_names, meta.profile.classes.ignore_index)["mIU"]
          for n, p in paths.items()}
load0 = os.getloadavg()
lat = interleaved_latency(paths, ((320, 180),), threads=1, repeats=a.repeats)
load1 = os.getloadavg()
rows = ["| graphs | engine | int8 ms | structured+int8 ms | speed-up | MAC ratio | time/MAC |",
        "|---|---|---:|---:|---:|---:|---:|"]
mac = macs["int8"] / macs["structured+int8"]
for floor in floors:
    for eng in ("ort", "openvino"):
        x = lat[f"int8 floor {floor}"][eng]["320x180"]
        y = lat[f"structured+int8 floor {floor}"][eng]["320x180"]
        rows.append(f"| floor {floor} | {eng} | {x:.2f} | {y:.2f} | {x / y:.2f} | {mac:.2f} | {x / y / mac:.2f} |")
for eng in ("ort", "openvino"):
    rows.append(f"| fp32 / structured | {eng} | {lat['fp32'][eng]['320x180']:.2f} | "
                f"{lat['structured'][eng]['320x180']:.2f} | | | |")
text = "\n".join(rows)
print(text)
print("load", load0, load1)
print(json.dumps(scores, indent=1))
(a.out / "result.json").write_text(json.dumps({"latency_ms": lat, "val_mIU": scores, "load": [load0, load1],
                                               "macs": macs, "repeats": a.repeats}, indent=1))
(a.out / "result.md").write_text(text + "\n")

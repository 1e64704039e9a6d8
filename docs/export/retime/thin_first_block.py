"""Usage: python docs/export/retime/thin_first_block.py CKPT DATA [ROUNDS]

Timing only (no fine-tuning): structured 0.3 at multiple 16, against the same with layers of
one multiple (16 filters: the full-resolution first block) rounded to 8, FP32 and INT8, one
interleaved pass, ORT and OpenVINO, 1 thread, 320x180."""
import copy
import os
import sys
import tempfile
from pathlib import Path

import onnx

import edgeseg.compress.structured as S
from edgeseg.compress.int8 import quantize_int8
from edgeseg.export.measure import interleaved_latency
from edgeseg.export.onnx_graph import export_onnx
from edgeseg.export.parity import load_net_frames
from edgeseg.train.checkpoint import load_trained_net

orig = S.round_channels
def thin(kept, current, multiple):
    return orig(kept, current, multiple // 2 if current <= multiple and multiple > 1 else multiple)
net, profile, _ = load_trained_net(sys.argv[1])
frames = load_net_frames(sys.argv[2], profile, split=profile.train.val_split, max_frames=2)
calib = load_net_frames(sys.argv[2], profile, split=profile.train.train_split, max_frames=16)
nets = {"fp32": net, "m16": S.prune_filters(copy.deepcopy(net), 0.3, channel_multiple=16)}
S.round_channels = thin
nets["m16 thin8"] = S.prune_filters(copy.deepcopy(net), 0.3, channel_multiple=16)
S.round_channels = orig
rows = {}
with tempfile.TemporaryDirectory() as tmp:
    paths = {}
    for name, one in nets.items():
        p = Path(tmp) / f"{name.replace(' ', '_')}.onnx"
        export_onnx(one, profile, p, verify=True, frames=frames, simplify=True, crf="stage")
        paths[name] = p
        q = Path(tmp) / f"{name.replace(' ', '_')}_int8.onnx"
        q.write_bytes(quantize_int8(onnx.load(str(p)), calib).SerializeToString())
        paths[name + "+int8"] = q
        macs = S.fcn_macs(one, 180, 320)
        rows[name] = rows[name + "+int8"] = macs
        print(name, S.filter_counts(one).get("features.conv1_1"), S.filter_counts(one).get("features.conv2_1"), macs / 1e9)
    lat = interleaved_latency(paths, ((320, 180),), threads=1, repeats=int(sys.argv[3]) if len(sys.argv) > 3 else 11)
for e in ("ort", "openvino"):
    for ref, child in (("fp32", "m16"), ("fp32", "m16 thin8"), ("fp32+int8", "m16+int8"), ("fp32+int8", "m16 thin8+int8")):
        a, b = lat[ref][e]["320x180"], lat[child][e]["320x180"]
        mr = rows[ref] / rows[child]
        print(f"{e:9s} {child:16s} {a:6.2f} -> {b:6.2f}  speed-up {a/b:.2f}  MAC ratio {mr:.2f}  time/MAC {a/b/mr:.2f}")
print(os.getloadavg())

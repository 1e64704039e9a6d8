"""The bundled default model: small, self-describing, torch-free at run time, and it segments the
bundled synthetic frames (seed 777, in no training set) the way its model card says."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edgeseg.pretrained import default_model_path, model_card_path

DATA = Path(__file__).parent / "data" / "warehouse"

# The default model's scores on the fixed subset: all six bundled frames (tests/data/warehouse,
# seed 777, in no training set), measured with `edgeseg eval` (2026-12-25, the issue-19 model
# of cycle 5 on randomised scenes; the 2026-12-20 model scored PA 0.8887 / mIU 0.6266 / trimap
# 0.5978, the 2026-12-16 model, trained on this scene alone, 0.9303 / 0.6916 / 0.6583). Re-pin
# these when the default model is replaced; the tests allow ± PIN_TOLERANCE.
#   "model": the shipped model (ONNX = checkpoint, FCN + CRF); "fcn_only": its FCN without CRF.
PRETRAINED_PINNED_SCORES = {
    "model": {"PA": 0.9262, "mIU": 0.7482, "trimap_mIU": 0.7150},
    "fcn_only": {"PA": 0.8915, "mIU": 0.6822, "trimap_mIU": 0.6372},
}
PIN_TOLERANCE = 0.01
# The CRF must beat the FCN alone by at least this much (measured: +0.066 mIU, +0.035 PA).
MIN_CRF_GAIN = 0.02


def _summary(scores: dict) -> dict[str, float]:
    return {"PA": scores["PA"], "mIU": scores["mIU"], "trimap_mIU": scores["trimap"]["20"]["mIU"]}


def _assert_pinned(measured: dict[str, float], key: str) -> None:
    for name, pinned in PRETRAINED_PINNED_SCORES[key].items():
        assert measured[name] == pytest.approx(pinned, abs=PIN_TOLERANCE), (key, name, measured)


def test_default_model_files_are_small_and_carry_their_pipeline() -> None:
    from edgeseg.runtime.model_file import read_pipeline_metadata
    from edgeseg.train.checkpoint import load_checkpoint

    onnx_path, checkpoint = default_model_path("onnx"), default_model_path("checkpoint")
    assert onnx_path.stat().st_size + checkpoint.stat().st_size <= 25e6
    metadata = read_pipeline_metadata(onnx_path)
    payload = load_checkpoint(checkpoint)
    assert metadata.profile == payload["profile"]
    profile = metadata.profile
    assert profile.name == "edge_fast" and profile.model.input == "rgb_h" and profile.crf.enabled
    assert profile.model.score_l2_norm and metadata.class_names == (
        "ground", "pallet", "person", "forklift", "marker", "void")
    assert payload["optimizer"] is None  # weights and profile only
    card = model_card_path().read_text()
    for needed in ("edge", "seed", "mIU", "minutes"):
        assert needed in card
    # The card's numbers are the files': parameter count and file sizes as stated.
    import re

    import torch

    params = sum(int(t.numel()) for t in payload["model"].values()
                 if isinstance(t, torch.Tensor) and t.is_floating_point())
    stated = re.search(r"([0-9.]+) M parameters", card)
    assert stated and float(stated.group(1)) == pytest.approx(params / 1e6, abs=0.01), params
    for path in (onnx_path, checkpoint, default_model_path("runtime"),
                 default_model_path("runtime_int8")):
        size = re.search(rf"`{re.escape(path.name)}` \| ([0-9.]+) MB", card)
        assert size and float(size.group(1)) == pytest.approx(path.stat().st_size / 1e6, abs=0.01)


def test_default_model_runs_without_torch_and_segments_the_bundled_frames() -> None:
    code = (
        "import sys, json\n"
        "from edgeseg.data.reader import DatasetReader\n"
        "from edgeseg.evaluation.predictors import OnnxPredictor\n"
        "from edgeseg.evaluation.runner import evaluate_split\n"
        "from edgeseg.pretrained import default_model_path\n"
        f"reader = DatasetReader({str(DATA)!r}, split='test')\n"
        "result = evaluate_split(OnnxPredictor(default_model_path()), reader, overlay_frames=0)\n"
        "assert 'torch' not in sys.modules\n"
        "s = result.scores\n"
        "print(json.dumps({'PA': s['PA'], 'mIU': s['mIU'], 'trimap_mIU': s['trimap']['20']['mIU'],"
        " 'frames': result.frames}))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    scores = json.loads(result.stdout.strip().splitlines()[-1])
    assert scores.pop("frames") == 6
    _assert_pinned(scores, "model")


def test_the_crf_beats_the_fcn_alone_on_the_bundled_frames() -> None:
    pytest.importorskip("torch")
    from edgeseg.data.reader import DatasetReader
    from edgeseg.evaluation.predictors import CheckpointPredictor
    from edgeseg.evaluation.runner import evaluate_split

    reader = DatasetReader(DATA, split="test")
    model = CheckpointPredictor(default_model_path("checkpoint"))
    assert model.net.crf is not None
    full = _summary(evaluate_split(model, reader, overlay_frames=0).scores)
    model.net.crf = None  # the same weights, FCN scores straight to argmax
    fcn = _summary(evaluate_split(model, reader, overlay_frames=0).scores)
    _assert_pinned(full, "model")
    _assert_pinned(fcn, "fcn_only")
    assert full["mIU"] >= fcn["mIU"] + MIN_CRF_GAIN, (full, fcn)
    assert full["PA"] >= fcn["PA"] + MIN_CRF_GAIN, (full, fcn)


def test_checkpoint_and_onnx_default_models_agree() -> None:
    pytest.importorskip("torch")
    from edgeseg.data.reader import DatasetReader
    from edgeseg.evaluation.predictors import CheckpointPredictor, OnnxPredictor

    reader = DatasetReader(DATA, split="test")
    onnx_model = OnnxPredictor(default_model_path("onnx"))
    torch_model = CheckpointPredictor(default_model_path("checkpoint"))
    for index in range(2):
        frame = reader[index]
        agreement = np.mean(onnx_model.predict(frame) == torch_model.predict(frame))
        assert agreement > 0.999, agreement


def test_the_int8_runtime_graph_carries_its_parents_pipeline_and_segments_like_it() -> None:
    """``edge_rgbh_crf_stage_int8.onnx``: the FP32 runtime file's pipeline and CRF, and through
    the runtime the same labels on >= 99 % of the pixels of the bundled frames (measured
    0.9958–0.9984), in a quarter of the file size."""
    from edgeseg.data.reader import DatasetReader
    from edgeseg.runtime import RuntimeConfig, Segmenter
    from edgeseg.runtime.model_file import read_pipeline_metadata

    fp32, int8 = default_model_path("runtime"), default_model_path("runtime_int8")
    assert int8.stat().st_size < 0.3 * fp32.stat().st_size
    a, b = read_pipeline_metadata(fp32), read_pipeline_metadata(int8)
    assert (a.profile, a.class_names, a.train_camera) == (b.profile, b.class_names, b.train_camera)
    assert b.crf.placement == "stage" and a.crf.config == b.crf.config
    for name, value in vars(a.crf.parameters).items():
        np.testing.assert_array_equal(value, getattr(b.crf.parameters, name))
    reader = DatasetReader(DATA, split="test")
    config = RuntimeConfig(engine="onnxruntime", threads=1)
    segment_fp32, segment_int8 = Segmenter.from_onnx(fp32, config), Segmenter.from_onnx(int8, config)
    for index in range(len(reader)):
        frame = reader[index]
        agreement = np.mean(segment_fp32(frame).labels == segment_int8(frame).labels)
        assert agreement >= 0.99, (index, agreement)


def test_the_int8_runtime_graph_has_int8_convolutions() -> None:
    """Read with the onnx library: 14 convolutions take int8 weights (4-D int8 tensors through
    DequantizeLinear); the first layer, the classifiers and the score upsamplers stay FP32."""
    onnx = pytest.importorskip("onnx")
    graph = onnx.load(str(default_model_path("runtime_int8"))).graph
    int8_kernels = {t.name for t in graph.initializer
                    if t.data_type == onnx.TensorProto.INT8 and len(t.dims) == 4}
    dequantised = {node.output[0] for node in graph.node
                   if node.op_type == "DequantizeLinear" and node.input[0] in int8_kernels}
    convs = [node for node in graph.node if node.op_type == "Conv"]
    int8_convs = [node for node in convs if node.input[1] in dequantised]
    assert len(int8_kernels) == 14 and len(int8_convs) == 14
    assert 0 < len(convs) - len(int8_convs) < len(int8_convs)

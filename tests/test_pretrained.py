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


def test_default_model_files_are_small_and_carry_their_pipeline() -> None:
    from edgeseg.runtime.model_file import read_pipeline_metadata
    from edgeseg.train.checkpoint import load_checkpoint

    onnx_path, checkpoint = default_model_path("onnx"), default_model_path("checkpoint")
    assert onnx_path.stat().st_size + checkpoint.stat().st_size <= 25e6
    metadata = read_pipeline_metadata(onnx_path)
    payload = load_checkpoint(checkpoint)
    assert metadata.profile == payload["profile"]
    profile = metadata.profile
    assert profile.name == "edge" and profile.model.input == "rgb_h" and profile.crf.enabled
    assert profile.model.score_l2_norm and metadata.class_names == (
        "ground", "pallet", "person", "forklift", "marker", "void")
    assert payload["optimizer"] is None  # weights and profile only
    card = model_card_path().read_text()
    for needed in ("edge", "seed", "mIU", "minutes"):
        assert needed in card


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
        "print(json.dumps({'PA': result.scores['PA'], 'mIU': result.scores['mIU']}))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    scores = json.loads(result.stdout.strip().splitlines()[-1])
    # Six frames only (the card's numbers are on 200): a broken model or preprocessing scores
    # far below these; the trained one is well above.
    assert scores["PA"] > 0.88 and scores["mIU"] > 0.6, scores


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

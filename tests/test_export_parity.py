"""The export's parity gate on real frames: the shipped model with the CRF in the graph passes,
a perturbed graph is refused (issue 22).

The frames are the first two of ``edgeseg synth --seed 1000 --resolution 320x180`` (frames
depend on seed and index only), the evaluation set of the issue's report: on its first frame
the in-graph CRF's scores differ from torch by 0.023 at a near-tied pixel (float32 rounding
through 10 mean-field iterations) while every label agrees, which an absolute |Δ| ≤ 0.01 gate
refused. One module fixture exports once (~10 s of tracing, the reason this file is slower
than most); the perturbed graph reuses the written file.
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import numpy as np
import pytest

from edgeseg.cli.main import main
from edgeseg.errors import ExportCheckError
from edgeseg.pretrained import default_model_path

onnx = pytest.importorskip("onnx")
pytest.importorskip("torch")

from edgeseg.export import parity  # noqa: E402
from edgeseg.export.onnx_graph import MAX_REL_DIFF, write_checked  # noqa: E402
from edgeseg.export.parity import ParityReport, compare_scores  # noqa: E402


@pytest.fixture(scope="module")
def shipped_export(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, int, str]:
    """(data folder, written ONNX file, exit code, stdout) of the issue's documented commands."""
    root = tmp_path_factory.mktemp("parity")
    data = root / "D"
    assert main(["synth", "--out", str(data), "--frames", "2", "--seed", "1000", "--resolution",
                 "320x180", "--split", "test=1.0", "--no-progress", "--workers", "1"]) == 0
    out = root / "m.onnx"
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = main(["export", "--model", str(default_model_path("checkpoint")), "--out", str(out),
                     "--eval-data", str(data), "--eval-split", "test"])
    return data, out, code, buffer.getvalue()


def test_shipped_model_with_crf_in_graph_is_written(shipped_export) -> None:
    from edgeseg.runtime.model_file import read_pipeline_metadata

    _, out, code, stdout = shipped_export
    assert code == 0 and out.is_file(), stdout
    assert read_pipeline_metadata(out).crf.placement == "graph"
    assert "argmax agreement 1.00000" in stdout and "of the score scale" in stdout


def test_perturbed_graph_is_refused_though_its_labels_mostly_agree(shipped_export, tmp_path) -> None:
    from onnx import numpy_helper

    from edgeseg.train.checkpoint import load_trained_net

    data, out, _, _ = shipped_export
    net, profile, _ = load_trained_net(default_model_path("checkpoint"))
    frames = parity.load_net_frames(data, profile, split="test", max_frames=2)
    reference = parity.torch_scores(net, frames)
    model = onnx.load(str(out))
    # The same offset on every class of the coarsest classifier's bias: the scores move by
    # more than the gate's share of their scale while the labels barely change (a uniform
    # shift cancels in softmax and argmax; fusion and CRF make it not quite uniform).
    for init in model.graph.initializer:
        if init.name.endswith("score_fr.bias"):
            bias = numpy_helper.to_array(init)
            init.CopyFrom(numpy_helper.from_array((bias + 0.5).astype(np.float32), init.name))
    seen: list[ParityReport] = []

    def check(tmp: Path) -> ParityReport:
        scores = parity.onnx_scores(parity.ort_session(tmp), frames)
        seen.append(compare_scores(scores, reference, "torch"))
        return seen[-1]

    target = tmp_path / "perturbed.onnx"
    with pytest.raises(ExportCheckError, match="of the score scale.*nothing written"):
        write_checked(model, target, check=check, min_agreement=0.99)
    assert list(tmp_path.iterdir()) == []
    # Argmax alone (at 99 %) would have let it through: the score gate is what refused it.
    assert seen[0].argmax_agreement >= 0.99 and seen[0].max_rel_diff > MAX_REL_DIFF, seen[0]
    assert write_checked(model, target, check=check, max_rel_diff=None, min_agreement=0.99)
    assert target.is_file()


def test_compare_scores_on_a_hand_computed_case() -> None:
    # Two classes, one pixel each frame. Reference logits (0, 0) → p = (1/2, 1/2); ours
    # (ln 3, 0) → p = (3/4, 1/4): Δp = 1/4, |Δ| = ln 3, scale max(|ref|) = 0 → counted as 1.
    ref = [np.zeros((2, 1, 1), np.float32), np.array([[[8.0]], [[-2.0]]], np.float32)]
    ours = [np.array([[[math.log(3)]], [[0.0]]], np.float32), ref[1] * 1.05]
    report = compare_scores(ours, ref, "hand")
    assert report.score_scale == 8.0
    assert report.max_abs_diff == pytest.approx(math.log(3), rel=1e-6)
    assert report.max_rel_diff == pytest.approx(math.log(3) / 8.0, rel=1e-6)
    assert report.max_prob_diff == pytest.approx(0.25, abs=1e-6)
    assert report.argmax_agreement == 1.0
    small = compare_scores([ours[0]], [ref[0]], "hand")
    assert small.score_scale == 0.0 and small.max_rel_diff == pytest.approx(math.log(3), rel=1e-6)

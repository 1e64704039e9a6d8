"""One evaluation, start to finish: the library side of ``edgeseg eval``.

Open the model (checkpoint or ONNX), score a split of a dataset folder, write the report files
(metrics JSON/CSV/Markdown, trimap PNG, overlays) and the model's resolved profile.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgeseg.config import write_resolved_profile
from edgeseg.data.reader import DatasetReader
from edgeseg.evaluation.outputs import eval_report, write_eval_outputs
from edgeseg.evaluation.predictors import open_model
from edgeseg.evaluation.runner import DEFAULT_TRIMAP_WIDTHS_PX, EvalResult, evaluate_split
from edgeseg.geometry.plane import GroundPlane


@dataclass(frozen=True)
class EvalRun:
    """What an evaluation measured (``result``), its JSON report and the files written."""

    result: EvalResult
    report: dict[str, Any]
    files: list[Path]


def evaluate_model(model: Path, data: Path, out: Path, *, split: str = "test",
                   device: str = "cpu", threads: int | None = None, without_crf: bool = False,
                   trimap_widths_px: Sequence[float] = DEFAULT_TRIMAP_WIDTHS_PX,
                   trimap_width_px: float = 20.0, overlay_frames: int = 4, max_frames: int = 0,
                   fallback_plane: GroundPlane | None = None,
                   progress: bool = False) -> EvalRun:
    """Evaluate ``model`` on ``data``/``split`` and write the reports into the folder ``out``
    (created by the caller). fallback_plane: the plane of frames whose own cannot be fitted
    (else the model profile's ``ground.fallback_plane``; without one they are skipped)."""
    predictor = open_model(model, device=device, threads=threads, without_crf=without_crf)
    reader = DatasetReader(data, split=split, validate=True)
    result = evaluate_split(predictor, reader, trimap_widths_px=trimap_widths_px,
                            trimap_width_px=trimap_width_px, overlay_frames=overlay_frames,
                            max_frames=max_frames, progress=progress,
                            fallback_plane=fallback_plane)
    report = eval_report(result, model=str(model), model_kind=predictor.kind, data=str(data),
                         split=split)
    files = write_eval_outputs(out, report, result)
    # The profile the model carries (its preprocessing and classes), as encode/train write it.
    files.append(write_resolved_profile(predictor.profile, out))
    return EvalRun(result, report, files)

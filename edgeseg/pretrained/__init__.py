"""The default model shipped with the package: the ``edge`` profile's RGB-H FCN + CRF.

``edge_rgbh_crf.onnx`` (ONNX Runtime, no torch) and ``edge_rgbh_crf.pt`` (the training
checkpoint without optimiser state) were trained on synthetic warehouse frames;
``MODEL_CARD.md`` next to them states the profile, data seeds, training time and metrics on a
freshly generated test split. Both files carry their profile and preprocessing spec.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from edgeseg.errors import InputError

DEFAULT_MODEL = "edge_rgbh_crf"
# "runtime": the same weights exported with ``--crf stage`` (FCN graph + trained CRF in the
# metadata), what ``edgeseg segment`` / ``edgeseg profile`` and ``default_runtime_model_path``
# use: the runtime's CRF stage is faster than the in-graph CRF and its iterations adjustable.
# "runtime_int8": the runtime file's INT8 graph (QDQ, calibrated on synthetic frames): the same
# labels within 1 % of the pixels at 1.1–1.6x the network's speed (MODEL_CARD.md).
_SUFFIX = {"onnx": ".onnx", "checkpoint": ".pt", "runtime": "_stage.onnx",
           "runtime_int8": "_stage_int8.onnx"}


def default_model_path(kind: Literal["onnx", "checkpoint", "runtime", "runtime_int8"] = "onnx"
                       ) -> Path:
    """Path of the bundled default model: ONNX with the CRF in the graph (``"onnx"``), the
    checkpoint (``"checkpoint"``), ONNX with the CRF as a runtime stage (``"runtime"``) or
    that file's INT8 graph (``"runtime_int8"``)."""
    if kind not in _SUFFIX:
        raise InputError(f"kind: expected one of {list(_SUFFIX)}, got {kind!r}")
    path = Path(__file__).with_name(DEFAULT_MODEL + _SUFFIX[kind])
    if not path.is_file():
        raise InputError(f"expected the bundled default model at {path}, got no file (a broken "
                         "install? reinstall edgeseg)")
    return path


def model_card_path() -> Path:
    """Path of the default model's card (Markdown)."""
    return Path(__file__).with_name("MODEL_CARD.md")

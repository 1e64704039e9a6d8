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
_SUFFIX = {"onnx": ".onnx", "checkpoint": ".pt"}


def default_model_path(kind: Literal["onnx", "checkpoint"] = "onnx") -> Path:
    """Path of the bundled default model as ONNX (``kind="onnx"``) or checkpoint."""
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

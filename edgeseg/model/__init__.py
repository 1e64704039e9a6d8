"""The network (thesis ch. 2.2.3, 2.3, 4.3–4.5): VGG16 FCN-8s variants and the CRF-RNN.

Training-side only (imports torch): the runtime never imports this package. Build a network
with ``build_model_from_profile(profile)`` or ``build_model(model=…, crf=…, num_classes=…)``.
"""

from edgeseg.model.builders import (
    build_crf,
    build_fcn,
    build_fcn8s,
    build_model,
    build_model_from_profile,
    check_combination,
)
from edgeseg.model.crf import CRFRNN
from edgeseg.model.net import SegmentationNet

__all__ = [
    "CRFRNN",
    "SegmentationNet",
    "build_crf",
    "build_fcn",
    "build_fcn8s",
    "build_model",
    "build_model_from_profile",
    "check_combination",
]

"""What the robot code needs from a segmenter: ``FrameSegmenter`` (frame → result).

Replay, the live worker and the ROS 2 node all drive a plain callable that returns the
runtime's ``SegmentationResult`` (labels, ``timings_ms``, ``overlay()``, ``colored_cloud()``,
``objects()``, ``class_colours``), so the segmenter is chosen in one place:
``onnx_segmenter`` builds the runtime's ``Segmenter.from_onnx``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from edgeseg.config.schema import GroundConfig
from edgeseg.frame import Frame
from edgeseg.preprocess.pipeline import FramePreprocessor
from edgeseg.runtime import RuntimeConfig, SegmentationResult, Segmenter

FrameSegmenter = Callable[[Frame], SegmentationResult]


def onnx_segmenter(model: str | Path, *, ground: GroundConfig | None = None,
                   threads: int | None = None, config: RuntimeConfig | None = None
                   ) -> Segmenter:
    """The runtime ``Segmenter`` of the ONNX file ``model`` for a robot's frame stream.

    ground: the ground-plane prior of the rig when it differs from the one in the model's
    profile (e.g. a table-top sensor); None keeps the model's. threads: engine threads
    (ignored when ``config`` is given). config: the full ``RuntimeConfig`` (default: a
    per-sequence plane, the model's engine choice, ONNX Runtime's threads not spinning: the
    replay and the live worker stream their frames, ``RuntimeConfig.spin_wait``).
    """
    config = config or RuntimeConfig(threads=threads, spin_wait=False)
    segmenter = Segmenter.from_onnx(model, config)
    if ground is not None:
        # RuntimeConfig carries a known plane but no prior to fit one with: the rig's prior
        # goes into the segmenter's preprocessor, built as the Segmenter builds its own.
        segmenter.preprocessor = FramePreprocessor(ground, segmenter.profile.encoding,
                                                   plane=config.plane,
                                                   plane_policy=config.plane_policy)
    return segmenter

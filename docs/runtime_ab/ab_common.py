"""What the side-by-side scripts of this folder share: an earlier copy of a runtime module
loaded from a file, the CRF's inputs on the profile frames, and the interleaved timing of old
against new."""
from __future__ import annotations

import importlib.util
import sys
import time
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

import numpy as np


def load_module(path: str, name: str) -> ModuleType:
    """The module in ``path`` (a copy of a runtime file from an earlier commit) as ``name``."""
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def interleaved(old: Callable[[Any], Any], new: Callable[[Any], Any], inputs: Sequence[Any],
                rounds: int, clock: Callable[[], float] = time.perf_counter
                ) -> tuple[np.ndarray, np.ndarray]:
    """Per input, the median ms of ``old(x)`` and ``new(x)`` over ``rounds`` rounds, the two
    called one after the other on every input of every round: (old (n,), new (n,))."""
    times = np.zeros((2, rounds, len(inputs)))
    for r in range(rounds):
        for i, x in enumerate(inputs):
            for k, fn in enumerate((old, new)):
                t = clock()
                fn(x)
                times[k, r, i] = clock() - t
    medians = np.median(times, axis=1) * 1e3
    return medians[0], medians[1]


def crf_inputs(seg: Any) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The CRF stage's inputs (scores (C, h, w), rgb (h, w, 3), encoded height (h, w)) for 4
    synthetic 960x540 profile frames through ``seg``'s scale, preprocess and infer stages."""
    from edgeseg.benchmarks.runtime_profile import synthetic_frames

    inputs = []
    for frame in synthetic_frames(4, 960, 540, seed=0):
        work = seg._infer(seg._prepare(frame))
        inputs.append((work.scores, work.small.rgb,
                       work.net_input.preprocessed.encoded.image_u8[..., 0]))
    return inputs

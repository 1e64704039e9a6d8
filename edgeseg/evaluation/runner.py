"""Run a model over a dataset split: confusion matrices (whole image and trimap bands), timing
and colourised overlays of the first frames (thesis § 4.2: the evaluation tool)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from edgeseg.config.schema import GroundConfig
from edgeseg.data.reader import DatasetReader
from edgeseg.errors import EdgesegError, InputError, NoValidDepthError, PlaneNotFoundError
from edgeseg.evaluation.metrics import (
    DEFAULT_TRIMAP_WIDTHS_PX,
    ConfusionAccumulator,
    scores_from_confusion,
)
from edgeseg.evaluation.predictors import Predictor
from edgeseg.frame import Frame
from edgeseg.geometry.camera import mask_invalid_points
from edgeseg.geometry.plane import GroundPlane
from edgeseg.preprocess.ground_plane import check_plane_prior, fit_ground_plane
from edgeseg.reports.progress import progress as progress_bar
from edgeseg.reports.visualize import colorize_labels, side_by_side


@dataclass
class EvalResult:
    """Scores (``ConfusionAccumulator.scores()`` plus per-class trimap scores at the headline
    width), frames evaluated, wall time, and (name, uint8 RGB image) overlays.

    skipped: (frame name, reason) of frames left out (no usable depth, or no plane and no
    ``ground.fallback_plane``); fallback_plane: names of frames that used the fallback plane.
    """

    scores: dict[str, Any]
    frames: int
    seconds: float
    overlays: list[tuple[str, np.ndarray]] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    fallback_plane: list[str] = field(default_factory=list)


def overlay_image(rgb: np.ndarray, labels: np.ndarray, predicted: np.ndarray,
                  colours: Sequence[Sequence[int]], ignore_index: int = 255) -> np.ndarray:
    """[image | ground truth | prediction over the image | errors in red], uint8 RGB."""
    truth = colorize_labels(labels, colours, ignore_index)
    guess = colorize_labels(predicted, colours, ignore_index)
    blended = (0.45 * rgb.astype(np.float32) + 0.55 * guess.astype(np.float32)).astype(np.uint8)
    wrong = (labels != predicted) & (labels != ignore_index)
    errors = (rgb.astype(np.float32) * 0.35).astype(np.uint8)
    errors[wrong] = (255, 0, 0)
    return side_by_side([rgb, truth, blended, errors],
                        ["image", "ground truth", "prediction", "errors"])


def _frame_with_plane(frame: Frame, ground: GroundConfig, fallback: GroundPlane | None
                      ) -> tuple[Frame, bool]:
    """``frame`` with a ground plane: its own, a fitted one, or ``fallback`` when the fit
    fails (then True). Raises the fit's error when there is no fallback."""
    if frame.ground_plane is not None:
        return frame, False
    try:
        return replace(frame, ground_plane=fit_ground_plane(frame.points, ground).plane), False
    except PlaneNotFoundError:
        if fallback is None:
            raise
        return replace(frame, ground_plane=fallback), True


@dataclass
class SplitTally:
    """One pass over frames before scoring: the summed confusion matrices (``accumulator``),
    wall time (s), overlays, skipped frames and fallback-plane frames. Tallies of disjoint
    frames merge exactly (``merge``: the matrices are summed, never their scores averaged),
    so a split cut into parts and evaluated anywhere scores as one pass over all of it."""

    accumulator: ConfusionAccumulator
    seconds: float = 0.0
    overlays: list[tuple[str, np.ndarray]] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    fallback_plane: list[str] = field(default_factory=list)
    where: str = ""

    def merge(self, other: SplitTally) -> None:
        """Add ``other`` (frames disjoint from these) into this tally."""
        self.accumulator.merge(other.accumulator)
        self.seconds += other.seconds
        self.overlays += other.overlays
        self.skipped += other.skipped
        self.fallback_plane += other.fallback_plane


def tally_split(predictor: Predictor, reader: DatasetReader, *,
                indices: Sequence[int] | None = None,
                trimap_widths_px: Sequence[float] = DEFAULT_TRIMAP_WIDTHS_PX,
                trimap_width_px: float = 20.0, overlay_frames: int = 4,
                max_frames: int = 0, progress: bool = False,
                fallback_plane: GroundPlane | None = None) -> SplitTally:
    """Run ``predictor`` over the frames ``indices`` of ``reader`` (default: every frame, the
    first ``max_frames`` if > 0) and sum their confusion matrices; see ``evaluate_split``
    for the per-frame policy. Overlays of the first ``overlay_frames`` frames scored."""
    profile = predictor.profile
    names = tuple(profile.classes.names)
    profile.classes.require(reader.info.class_names, reader.info.root)
    if not trimap_width_px > 0 or not all(w > 0 for w in trimap_widths_px):
        raise InputError(f"--trimap-width(s): expected positive band widths in px, got "
                         f"{trimap_width_px} and {list(trimap_widths_px)}")
    if overlay_frames < 0 or max_frames < 0:
        raise InputError(f"--overlays/--max-frames: expected counts of at least 0, got "
                         f"{overlay_frames} and {max_frames}")
    fallback = fallback_plane
    if fallback is None and profile.ground.fallback_plane is not None:
        fallback = GroundPlane.from_coefficients(profile.ground.fallback_plane)
    if fallback is not None:
        check_plane_prior(fallback, profile.ground, "fallback plane")
    widths = tuple(sorted({float(w) for w in trimap_widths_px} | {float(trimap_width_px)}))
    tally = SplitTally(ConfusionAccumulator(names, profile.classes.ignore_index, widths),
                       where=str(reader.info.root))
    if indices is None:
        indices = range(len(reader) if max_frames <= 0 else min(max_frames, len(reader)))
    started = time.perf_counter()
    for index in progress_bar(indices, enabled=progress, desc="eval", unit="frame"):
        frame = reader[index]
        try:
            points, _ = mask_invalid_points(frame.points)
            if points is not frame.points:
                frame = replace(frame, points=points)
            frame, fell_back = _frame_with_plane(frame, profile.ground, fallback)
            predicted = predictor.predict(frame)
        except (NoValidDepthError, PlaneNotFoundError) as err:
            tally.skipped.append((frame.name, str(err)))
            continue
        except EdgesegError as err:  # anything else stops the run: say which frame
            raise type(err)(f"frame {frame.name!r} of {reader.info.root}: {err}") from None
        if fell_back:
            tally.fallback_plane.append(frame.name)
        tally.accumulator.add(frame.labels, predicted)
        if len(tally.overlays) < overlay_frames:
            tally.overlays.append((frame.name, overlay_image(frame.rgb, frame.labels, predicted,
                                                             reader.info.class_colours,
                                                             profile.classes.ignore_index)))
    tally.seconds = time.perf_counter() - started
    return tally


def score_tally(tally: SplitTally, trimap_width_px: float = 20.0) -> EvalResult:
    """The scores of a (merged) tally; ``InputError`` when no frame was scored."""
    accumulator = tally.accumulator
    skipped = tally.skipped
    if accumulator.frames == 0:
        raise InputError(f"{tally.where}: expected at least one frame that can be evaluated, "
                         f"got {len(skipped)} skipped (first: {skipped[0][0]}: {skipped[0][1]})"
                         if skipped else f"{tally.where}: expected frames to evaluate, got none")
    names = accumulator.class_names
    scores = accumulator.scores()
    band = scores_from_confusion(accumulator.bands[float(trimap_width_px)], names)
    scores["trimap_width_px"] = float(trimap_width_px)
    scores["trimap_per_class"] = {n: {"PA": band["per_class"][n]["PA"],
                                      "IU": band["per_class"][n]["IU"]} for n in names}
    return EvalResult(scores, accumulator.frames, tally.seconds, tally.overlays, skipped,
                      tally.fallback_plane)


def evaluate_split(predictor: Predictor, reader: DatasetReader, *,
                   trimap_widths_px: Sequence[float] = DEFAULT_TRIMAP_WIDTHS_PX,
                   trimap_width_px: float = 20.0, overlay_frames: int = 4,
                   max_frames: int = 0, progress: bool = False,
                   fallback_plane: GroundPlane | None = None) -> EvalResult:
    """Evaluate ``predictor`` on every frame of ``reader`` (the first ``max_frames`` if > 0).

    fallback_plane: the plane for frames whose plane cannot be fitted (overrides the
    profile's ``ground.fallback_plane``); checked against the mount prior.

    Per-frame policy (docs/usage.md, "Errors and exit codes"): frames without a recorded
    ground plane get one fitted per frame (as in training); where no plane matching the
    mount prior can be fitted, the profile's ``ground.fallback_plane`` is used (listed in
    ``fallback_plane``), or without one the frame is skipped. Frames without usable depth are
    skipped. Skipped frames are counted and listed (``skipped``), never scored; any other
    error stops the evaluation and names the frame. Points no camera can measure (±inf,
    z ≤ 0) count as no return.
    """
    tally = tally_split(predictor, reader, trimap_widths_px=trimap_widths_px,
                        trimap_width_px=trimap_width_px, overlay_frames=overlay_frames,
                        max_frames=max_frames, progress=progress, fallback_plane=fallback_plane)
    return score_tally(tally, trimap_width_px)

"""The training sample stream: position → (epoch, frame) → augmented, balanced, cropped sample.

Every sample is a pure function of (seed, stage, position in the stream), so a resumed run,
a run with DataLoader workers and a DDP run with N processes all see exactly the samples of
an uninterrupted single-process run: position p of stage s is frame ``order(s, p // F)[p % F]``
of a seeded permutation (F frames), augmented with the frame dataset's (seed, epoch, index)
randomness and cropped at a seeded offset.

With resampled sources (``data.resampled_sources``), slot k of optimiser step t (S positions a
step) draws u = ((k + 0.5) / S + t·φ) mod 1 (φ the golden-ratio fraction): source i takes the
slots whose u falls in its share of [0, 1), so every step holds floor or ceil of fraction x S
samples of it and the long-run share is exact; its frame is ``order_i(p // F_i)[p % F_i]`` of
its own seeded permutation. Still a pure function of the position.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from edgeseg.data.torch_dataset import SegmentationDataset
from edgeseg.errors import InputError, NoValidDepthError


def sample_seed(seed: int, stage_index: int, position: int, stream: int) -> np.random.SeedSequence:
    """The seed of one sample's randomness (stream: 0 order, 1 crop, 2 dropout)."""
    return np.random.SeedSequence([seed, stage_index, position, stream])


def dropout_seed(seed: int, stage_index: int, position: int) -> int:
    """A torch seed for the forward pass of sample ``position`` (dropout masks follow the
    sample, not the process, so DDP and resumed runs draw the same masks)."""
    return int(sample_seed(seed, stage_index, position, 2).generate_state(1, np.uint64)[0] >> 1)


# The fractional part of the golden ratio: the step-to-step rotation of the slot pattern
# (a Weyl sequence), so no slot of a step is always the same source.
GOLDEN_FRACTION = 0.6180339887498949


@dataclass(frozen=True)
class StreamSource:
    """A resampled source of the stream: its frames (already at the training scale) and share."""

    name: str
    fraction: float
    frames: SegmentationDataset


def source_of_slot(step: int, slot: int, positions_per_step: int,
                   fractions: Sequence[float]) -> int:
    """Which source slot ``slot`` of optimiser step ``step`` reads: 0 the main folder, i + 1
    the resampled source with share ``fractions[i]`` (see the module docstring)."""
    u = ((slot + 0.5) / positions_per_step + step * GOLDEN_FRACTION) % 1.0
    edge = 0.0
    for i, fraction in enumerate(fractions):
        edge += fraction
        if u < edge:
            return i + 1
    return 0


class SampleStream(torch.utils.data.Dataset):
    """Dataset over stream positions: ``stream[p]`` is the sample at position ``p``.

    frames: the split's ``SegmentationDataset`` (augmenting and balancing as configured);
    crop_size: (width, height) or None. crop_schedule: progressive crops
    ((until_fraction, width, height), ...) of ``train.crop_schedule``: position p belongs to
    optimiser step p // positions_per_step of ``iterations``, and steps before until_fraction x
    iterations take that crop (so every crop of one batch has one size). Samples are those of
    ``SegmentationDataset`` plus ``"position"`` and ``"source"`` (0 main, i + 1 ``sources[i]``).
    sources: resampled sources mixed into every step (``StreamSource``; empty: the stream of
    the main frames alone, position for position).
    augment_crop_only: augmenting frames warp straight to the crop (``train.augment_crop_only``):
    the colour work and the height encoding skip the pixels a crop of the whole augmented
    frame would drop, and the crop's corner is uniform over the scaled frame.
    """

    def __init__(self, frames: SegmentationDataset, *, seed: int, stage_index: int,
                 crop_size: tuple[int, int] | None, ignore_index: int = 255,
                 crop_schedule: tuple[tuple[float, int, int], ...] = (), iterations: int = 1,
                 positions_per_step: int = 1, sources: Sequence[StreamSource] = (),
                 augment_crop_only: bool = False) -> None:
        if len(frames) == 0 or any(len(source.frames) == 0 for source in sources):
            raise InputError("training split: expected at least one frame, got none")
        self.frames = frames
        self.seed = seed
        self.stage_index = stage_index
        self.crop_size = crop_size
        self.ignore_index = ignore_index
        self.crop_schedule = crop_schedule
        self.iterations = iterations
        self.positions_per_step = positions_per_step
        self.sources = tuple(sources)
        self.augment_crop_only = augment_crop_only
        self._orders: dict[tuple[int, int], np.ndarray] = {}

    def crop_of(self, position: int) -> tuple[int, int] | None:
        """The (width, height) crop of stream position ``position`` (None: whole frames)."""
        step = position // self.positions_per_step
        for until, width, height in self.crop_schedule:
            if step < until * self.iterations:
                return (width, height)
        return self.crop_size

    def __len__(self) -> int:
        return 2**62  # positions are unbounded; samplers say which ones to read

    def source_of(self, position: int) -> int:
        """The source of stream position ``position``: 0 main, i + 1 ``sources[i]``."""
        if not self.sources:
            return 0
        step, slot = divmod(position, self.positions_per_step)
        return source_of_slot(step, slot, self.positions_per_step,
                              [source.fraction for source in self.sources])

    def frame_of(self, position: int, source: int = 0) -> tuple[int, int]:
        """(epoch, frame index) of stream position ``position`` in ``source``'s frames."""
        n = len(self.frames if source == 0 else self.sources[source - 1].frames)
        epoch = position // n
        if (source, epoch) not in self._orders:
            # The main folder's seed is that of a stream without sources (runs stay comparable).
            key = [self.seed, self.stage_index, epoch] + ([source] if source else [])
            rng = np.random.default_rng(np.random.SeedSequence(key))
            self._orders = {k: v for k, v in self._orders.items() if k[0] != source}
            self._orders[(source, epoch)] = rng.permutation(n)  # one epoch a source cached
        return epoch, int(self._orders[(source, epoch)][position % n])

    @staticmethod
    def _fallback(frames: SegmentationDataset, index: int, crop_first: bool
                  ) -> dict[str, torch.Tensor | int]:
        """A sample whose view holds no valid depth has nothing to encode. A crop-first window
        (all beyond the frame, or a hole) takes the whole-frame path, as without the key; a
        whole augmented frame that has none (a zoom into a region beyond the sensor's range:
        first seen at step 9,806 of a 20,000-step randomised run) takes the frame as read.
        Only a frame without valid depth as read is an error."""
        if crop_first:
            try:
                return dict(frames.sample(index))
            except NoValidDepthError:
                pass
        return dict(frames.sample(index, augment=False))

    def __getitem__(self, position: int) -> dict[str, torch.Tensor | int]:
        source = self.source_of(position)
        epoch, index = self.frame_of(position, source)
        frames = self.frames if source == 0 else self.sources[source - 1].frames
        frames.set_epoch(epoch)
        crop = self.crop_of(position)
        crop_first = self.augment_crop_only and crop is not None and frames.augmenter is not None
        try:
            # Cropping first, the crop below is the whole sample (its corner draws stay, unused).
            sample = dict(frames.sample(index, crop if crop_first else None))
        except NoValidDepthError:
            sample = self._fallback(frames, index, crop_first)
        sample["position"] = position
        sample["source"] = source
        if crop is None:
            return sample
        width, height = crop
        h, w = sample["labels"].shape
        if w < width or h < height:
            raise InputError(f"train.crop_size: expected frames of at least {width}x{height}, got "
                             f"{w}x{h} (frame {index})")
        rng = np.random.default_rng(sample_seed(self.seed, self.stage_index, position, 1))
        y0 = int(rng.integers(0, h - height + 1))
        x0 = int(rng.integers(0, w - width + 1))
        for key in ("rgb", "depth"):
            sample[key] = sample[key][:, y0:y0 + height, x0:x0 + width].contiguous()
        sample["labels"] = sample["labels"][y0:y0 + height, x0:x0 + width].contiguous()
        return sample


class PositionSampler(torch.utils.data.Sampler[int]):
    """Yields the stream positions one process reads, from ``start`` (a resumed run) on.

    Optimiser step t consumes positions t·S … t·S + S − 1, S = batch_size · accumulate_steps;
    micro-batch k of a step (batch_size positions) goes to rank k mod world_size.
    """

    def __init__(self, *, start_step: int, end_step: int, batch_size: int, accumulate_steps: int,
                 rank: int = 0, world_size: int = 1) -> None:
        if accumulate_steps % world_size:
            raise InputError(f"train.accumulate_steps: expected a multiple of the {world_size} "
                             f"processes, got {accumulate_steps}")
        self.start, self.end = start_step, end_step
        self.batch, self.accumulate = batch_size, accumulate_steps
        self.rank, self.world = rank, world_size

    def __len__(self) -> int:
        return (self.end - self.start) * self.batch * (self.accumulate // self.world)

    def __iter__(self) -> Iterator[int]:
        per_step = self.batch * self.accumulate
        for step in range(self.start, self.end):
            for micro in range(self.rank, self.accumulate, self.world):
                first = step * per_step + micro * self.batch
                yield from range(first, first + self.batch)

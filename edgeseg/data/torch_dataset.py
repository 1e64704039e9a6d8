"""The torch ``Dataset`` for training: reader → (augmentation) → the shared preprocessing.

Imported by training code only: it imports torch, so ``edgeseg``, ``edgeseg.data`` and
``edgeseg.runtime`` never import it. It does not reimplement preprocessing: the frame gets its
ground plane and its network input from ``FramePreprocessor`` (plane policy ``per_frame``), the
one frame → network-input path the runtime uses too (a parity test checks it).
"""

from __future__ import annotations

import numpy as np
import torch

from edgeseg.config.schema import Profile
from edgeseg.data.augment import DonorPool, FrameAugmenter
from edgeseg.data.balance import check_balance_config, subsample_ignore
from edgeseg.data.reader import DatasetReader
from edgeseg.frame import Frame
from edgeseg.preprocess.pipeline import FramePreprocessor
from edgeseg.preprocess.resample import resize_frame, scaled_size

# contract: keys of every sample; training code and collate functions rely on them.
SAMPLE_KEYS = ("rgb", "depth", "labels", "index")


class SegmentationDataset(torch.utils.data.Dataset):
    """Samples of one split: ``{"rgb": float32 (3, H, W), "depth": float32 (C, H, W) (C = 0 for
    a profile whose ``model.input`` is ``rgb``),
    "labels": int64 (H, W) (255 = ignore), "index": int}``, inputs minus the profile's means.

    augment: apply the profile's ``augment`` section (with cut-and-paste donors from this
    split); balance_labels: apply ``balance.method: ignore_subsample`` to the labels.
    Randomness is a function of (seed, epoch, index): call ``set_epoch`` each epoch.
    target_focal_px: (fx, fy) in pixels: frames are first resampled to that camera's pixel
    scale by the runtime's scale stage (``edgeseg.preprocess.resample``; a resampled source of
    ``data.resampled_sources``), then augmented; None reads them at their own size.
    """

    def __init__(self, reader: DatasetReader, profile: Profile, *, augment: bool = False,
                 balance_labels: bool = False, seed: int = 0,
                 target_focal_px: tuple[float, float] | None = None) -> None:
        names = tuple(profile.classes.names)
        profile.classes.require(reader.info.class_names, reader.info.root)
        check_balance_config(profile.balance, len(names))
        self.reader = reader
        self.profile = profile
        self.seed = seed
        self.target_focal_px = target_focal_px
        self.epoch = 0
        self.preprocessor = FramePreprocessor(profile.ground, profile.encoding,
                                              plane_policy="per_frame")
        self.balance_labels = balance_labels and profile.balance.method == "ignore_subsample"
        # A net without a depth input (the rgb stage) is given an empty depth: its samples skip
        # the depth encoding and hole filling (1.3 ms of a 256x144 sample in the stream alone,
        # about 20 ms of a 4-crop step in the loop: docs/training.md). The CRF cannot read
        # height without a depth input (``check_combination``), so nothing else needs it.
        self.needs_depth = profile.model.input != "rgb"
        # Decoded frames with their ground planes, kept after the first read when set (the
        # training loop's ``data_cache`` lever): later epochs skip PNG decoding and plane fits.
        self.cache_frames = False
        self._cache: dict[int, Frame] = {}
        self.augmenter = None
        self.donors: DonorPool | None = None
        if augment and profile.augment.enabled:
            self.donors = DonorPool(load=self.load_frame, class_pixels=reader.class_pixels())
            self.augmenter = FrameAugmenter(profile.augment, class_names=names,
                                            ignore_index=profile.classes.ignore_index,
                                            donors=self.donors)

    def __len__(self) -> int:
        return len(self.reader)

    def share_cache(self, store: dict[int, Frame] | None) -> None:
        """Keep decoded frames in ``store`` (turns ``cache_frames`` on): datasets of the same
        split and preprocessing (a run's stages) then decode each frame once, not once each.
        The frames are the same either way (reader, resampling and plane fit are fixed by the
        split, ``target_focal_px`` and ``profile.ground``, which a run's stages share).
        None: no cache (off, and nothing kept). The cut-and-paste donors' object regions are
        kept alongside (``DonorPool.keep_objects``): of fixed frames they are fixed too."""
        self.cache_frames = store is not None
        self._cache = store if store is not None else {}
        if self.donors is not None:
            self.donors.set_keep_objects(store is not None)

    def set_epoch(self, epoch: int) -> None:
        """Make the next pass draw new augmentations (deterministically per epoch)."""
        self.epoch = int(epoch)

    def load_frame(self, index: int) -> Frame:
        """Frame ``index`` as read (resampled to ``target_focal_px``), with a ground plane
        (fitted if the folder has none)."""
        cached = self._cache.get(index)
        if cached is not None:
            return cached
        frame = self.reader[index]
        if self.target_focal_px is not None:
            # The runtime's order: scale first, then the plane fit (on the cloud the net sees).
            assert frame.intrinsics is not None  # the reader gives every frame intrinsics
            size = scaled_size(frame.size, frame.intrinsics, *self.target_focal_px)
            frame = resize_frame(frame, size, frame.intrinsics)
        frame = self.preprocessor.with_ground_plane(frame)
        if self.cache_frames:
            self._cache[index] = frame
        return frame

    def frame(self, index: int, out_size: tuple[int, int] | None = None, *,
              augment: bool = True) -> Frame:
        """The (augmented) frame behind sample ``index``; ``out_size`` (w, h): the augmenter's
        output window (ignored without augmentation); augment False: the frame as read."""
        frame = self.load_frame(index)
        if self.augmenter is not None and augment:
            frame = self.augmenter(frame, self._rng(index, 1), out_size=out_size)
        return frame

    def _rng(self, index: int, stream: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([self.seed, self.epoch, index, stream]))

    def __getitem__(self, index: int) -> dict[str, torch.Tensor | int]:
        return self.sample(index)

    def sample(self, index: int, out_size: tuple[int, int] | None = None, *,
               augment: bool = True) -> dict[str, torch.Tensor | int]:
        """Sample ``index`` (see the class); ``out_size`` and ``augment``: as in ``frame``."""
        frame = self.frame(index, out_size, augment=augment)
        assert frame.rgb is not None and frame.labels is not None and frame.ground_plane
        if self.needs_depth:
            net_input = self.preprocessor.network_input(frame)
            rgb, depth = net_input.rgb, net_input.depth
        else:
            rgb = self.preprocessor.rgb_input(frame)
            depth = np.zeros((0, *rgb.shape[1:]), np.float32)
        labels = frame.labels
        if self.balance_labels:
            labels = subsample_ignore(labels, self.profile.balance.keep_fractions,
                                      self._rng(index, 2), self.profile.classes.ignore_index)
        return {"rgb": torch.from_numpy(rgb), "depth": torch.from_numpy(depth),
                "labels": torch.from_numpy(labels.astype(np.int64)), "index": index}

"""The profile's data sections: training data (``data``), augmentation (``augment``) and class
balancing (``balance``), as frozen dataclasses with range checks (thesis § 4.1).

Defaults are the thesis's recipe where it gives one: the augmentations of § 4.1 "Data
Augmentation" are all on, and balancing is the ignore-label subsampling whose result is
table 4.3 (per-class keep fractions derived in ``edgeseg.data.balance``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from edgeseg.config.checks import check_range
from edgeseg.errors import ConfigError


def check_span(name: str, span: tuple[float, float], lo: float, hi: float) -> None:
    """Raise ``ConfigError`` unless ``lo <= span[0] <= span[1] <= hi`` (a [min, max] range that
    may be a single value)."""
    a, b = span
    if not (lo <= a <= b <= hi):
        raise ConfigError(f"{name}: expected [min, max] with {lo} <= min <= max <= {hi}, "
                          f"got {list(span)}")


@dataclass(frozen=True)
class ResampledSource:
    """A high-resolution dataset resampled to the training scale for part of every batch.

    name: how ``edgeseg train --data MAIN NAME=DIR`` names its folder (letters, digits, ``_``,
        ``-``); fraction: the share of training samples drawn from it (stratified per optimiser
        step: each step of S samples takes floor or ceil of fraction x S of them);
    split: the folder's split to read. Its frames (e.g. 640x360 or 960x540 renders of the same
    scenes) go through the runtime's scale stage (``edgeseg.preprocess.resample``) to the main
    folder's pixel scale before augmentation, so the net sees the colour statistics the
    runtime gives it (area-averaged colour) rather than only native low-resolution renders.
    """

    name: str
    fraction: float
    split: str = "train"

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c in "_-" for c in self.name):
            raise ConfigError(f"name: expected letters, digits, '_' or '-', got {self.name!r}")
        if not 0.0 < self.fraction < 1.0:
            raise ConfigError(f"fraction: expected a share in (0, 1), got {self.fraction}")
        if not self.split:
            raise ConfigError("split: expected a split name, got ''")


@dataclass(frozen=True)
class DataConfig:
    """Where training frames come from and how they are read.

    ``scene``: the bundled scene YAML (``profiles/scenes/<name>.yaml``) or a path, used when
    training data is generated with ``edgeseg synth``; ``frames``/``seed``/``resolution`` are
    that generation's size, seed and (width, height). ``depth_scale_m`` is used for folders
    whose ``dataset.yaml`` does not state it. ``validate``: check every file before training.
    ``resampled_sources``: high-resolution folders mixed into every batch after the runtime's
    scale stage (``ResampledSource``); fractions sum to less than 1 (the rest: the main folder).
    """

    scene: str = "warehouse"
    frames: int = 500
    seed: int = 0
    resolution: tuple[int, int] = (960, 540)
    depth_scale_m: float = 0.001
    validate: bool = True
    resampled_sources: tuple[ResampledSource, ...] = ()

    def __post_init__(self) -> None:
        names = [s.name for s in self.resampled_sources]
        if len(set(names)) != len(names):
            raise ConfigError(f"resampled_sources: expected distinct names, got {names}")
        total = sum(s.fraction for s in self.resampled_sources)
        if total >= 1.0:
            raise ConfigError(f"resampled_sources: expected fractions summing to less than 1 (the "
                              f"rest comes from the main --data folder), got {total:g}")
        if not self.scene:
            raise ConfigError("scene: expected a scene name or YAML path, got ''")
        check_range("frames", self.frames, 1, 10_000_000)
        check_range("seed", self.seed, 0, 2**32 - 1)
        w, h = self.resolution
        if not (16 <= w <= 8192 and 16 <= h <= 8192):
            raise ConfigError(f"resolution: expected [width, height] in 16..8192, got {[w, h]}")
        check_range("depth_scale_m", self.depth_scale_m, 1e-6, 1.0)


@dataclass(frozen=True)
class AugmentConfig:
    """Thesis § 4.1 augmentations; each is applied to RGB, points and labels together.

    Geometric ones (mirror, scale, crop, rotation) move the organized cloud and the ground
    plane with the image (see ``edgeseg.data.augment``), so H recomputed from them stays the
    height over the floor. Probabilities are per frame; ``0`` switches a transform off.
    """

    enabled: bool = True
    mirror_probability: float = 0.5
    # Zoom factor; > 1 magnifies (a longer focal length), < 1 shrinks and pads with ignore.
    scale_range: tuple[float, float] = (0.8, 1.25)
    # Output (width, height) of the random crop; None keeps the input size.
    crop_size: tuple[int, int] | None = None
    # Camera roll about the optical axis, degrees, uniform in ±rotation_deg.
    rotation_deg: float = 10.0
    brightness: float = 0.25
    contrast: float = 0.25
    saturation: float = 0.25
    hue_deg: float = 8.0
    # Cut-and-paste objects from other frames; classes are drawn ∝ (1 / frequency)^power.
    cut_paste_probability: float = 0.5
    cut_paste_max_objects: int = 3
    cut_paste_classes: tuple[str, ...] = ("pallet", "person", "forklift", "marker")
    cut_paste_power: float = 1.0
    # Replace the RGB of "void" pixels with another frame or a generated pattern.
    void_replace_probability: float = 0.3
    # Generated floor markers ("Q63"), pasted in perspective onto ground pixels.
    marker_probability: float = 0.5
    marker_max_count: int = 2
    marker_size_m: tuple[float, float] = (0.3, 0.6)
    # Against colour shortcuts (issue 14; all off by default), applied after the jitter in
    # this order, each with its own probability per frame: grayscale; Gaussian blur (sigma
    # in px); Gaussian noise (sigma in 8-bit units); JPEG re-encoding (quality); colour
    # dropout — the whole RGB image replaced by its mean colour, so only H is left to use.
    grayscale_probability: float = 0.0
    blur_probability: float = 0.0
    blur_sigma_px: tuple[float, float] = (0.5, 1.5)
    noise_probability: float = 0.0
    noise_sigma: tuple[float, float] = (2.0, 10.0)
    jpeg_probability: float = 0.0
    jpeg_quality: tuple[int, int] = (20, 80)
    colour_dropout_probability: float = 0.0

    def __post_init__(self) -> None:
        for name in ("grayscale_probability", "blur_probability", "noise_probability",
                     "jpeg_probability", "colour_dropout_probability"):
            check_range(name, getattr(self, name), 0.0, 1.0)
        check_span("blur_sigma_px", self.blur_sigma_px, 0.0, 20.0)
        check_span("noise_sigma", self.noise_sigma, 0.0, 100.0)
        check_span("jpeg_quality", self.jpeg_quality, 1, 100)
        for name in ("mirror_probability", "cut_paste_probability", "void_replace_probability",
                     "marker_probability"):
            check_range(name, getattr(self, name), 0.0, 1.0)
        check_span("scale_range", self.scale_range, 0.1, 10.0)
        if self.crop_size is not None:
            w, h = self.crop_size
            if not (8 <= w <= 8192 and 8 <= h <= 8192):
                raise ConfigError(f"crop_size: expected [width, height] in 8..8192 or null, got "
                                  f"{[w, h]}")
        check_range("rotation_deg", self.rotation_deg, 0.0, 180.0)
        check_range("brightness", self.brightness, 0.0, 1.0)
        check_range("contrast", self.contrast, 0.0, 1.0)
        check_range("saturation", self.saturation, 0.0, 1.0)
        check_range("hue_deg", self.hue_deg, 0.0, 180.0)
        check_range("cut_paste_max_objects", self.cut_paste_max_objects, 0, 100)
        check_range("cut_paste_power", self.cut_paste_power, 0.0, 10.0)
        check_range("marker_max_count", self.marker_max_count, 0, 100)
        check_span("marker_size_m", self.marker_size_m, 0.01, 10.0)


@dataclass(frozen=True)
class BalanceConfig:
    """Class balancing (thesis § 4.1 "Class Balancing").

    method: ``inverse_frequency`` weights each pixel's loss by 1 / (its class's frequency in
        the batch) (eq. 4.4); ``median_frequency`` by median(freq) / freq over the training
        set; ``ignore_subsample`` sets a random share of each class's labels to ignore,
        keeping ``keep_fractions[c]`` (order of ``classes.names``; table 4.3); ``none``.
    max_weight: cap for the loss weights (eq. 4.4 lets one pixel outweigh thousands); None =
        no cap.
    """

    method: Literal["none", "inverse_frequency", "median_frequency", "ignore_subsample"] = (
        "ignore_subsample")
    # Thesis table 4.2 → 4.3: ground and void subsampled, the rest kept.
    keep_fractions: tuple[float, ...] = (0.2, 1.0, 1.0, 1.0, 1.0, 0.15)
    max_weight: float | None = None

    def __post_init__(self) -> None:
        if self.method not in ("none", "inverse_frequency", "median_frequency", "ignore_subsample"):
            raise ConfigError(f"method: expected one of none, inverse_frequency, median_frequency, "
                              f"ignore_subsample, got {self.method!r}")
        if not self.keep_fractions:
            raise ConfigError("keep_fractions: expected one fraction per class, got []")
        for i, keep in enumerate(self.keep_fractions):
            check_range(f"keep_fractions[{i}]", keep, 0.0, 1.0)
        if self.max_weight is not None:
            check_range("max_weight", self.max_weight, 1.0, 1e9)

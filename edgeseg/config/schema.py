"""The profile's sections as frozen dataclasses, with their range checks.

Every field has the thesis's value as default (thesis § 4.1), so ``Profile()`` is the thesis
recipe. ``__post_init__`` checks ranges and combinations and raises
``ConfigError`` naming the field; the loader prefixes the section, so a user reads
``encoding.height_range_m: expected lo < hi, got (5.0, 0.0)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from edgeseg.config.checks import check_interval, check_range
from edgeseg.config.compress import CompressConfig
from edgeseg.config.data import AugmentConfig, BalanceConfig, DataConfig
from edgeseg.config.model import ENCODING_CHANNELS, CRFConfig, ModelConfig
from edgeseg.config.train import TrainConfig
from edgeseg.errors import ConfigError, InputError

DEFAULT_CLASS_NAMES = ("ground", "pallet", "person", "forklift", "marker", "void")


@dataclass(frozen=True)
class ClassesConfig:
    """The label set. Index = position in ``names``; ``ignore_index`` marks unlabelled pixels."""

    names: tuple[str, ...] = DEFAULT_CLASS_NAMES
    ignore_index: int = 255

    def __post_init__(self) -> None:
        if not 2 <= len(self.names) <= 254:
            raise ConfigError(f"names: expected 2 to 254 class names, got {len(self.names)}")
        if len(set(self.names)) != len(self.names):
            raise ConfigError(f"names: expected unique class names, got {list(self.names)}")
        check_range("ignore_index", self.ignore_index, len(self.names), 255)

    def mismatch(self, names: Sequence[str], source: object) -> str | None:
        """None when ``names`` are these classes in this order, else the "expected …, got …"
        message naming ``source`` (a dataset folder, a model file)."""
        if tuple(names) == tuple(self.names):
            return None
        return f"{source}: expected the classes {list(self.names)}, got {list(names)}"

    def require(self, names: Sequence[str], source: object) -> None:
        """Raise ``InputError`` unless ``names`` are these classes in this order."""
        problem = self.mismatch(names, source)
        if problem is not None:
            raise InputError(problem)


@dataclass(frozen=True)
class GroundConfig:
    """RANSAC ground-plane fit and the camera-mount prior that tells the floor from a wall.

    Frames: camera frame (x right, y down, z forward, metres). ``expected_normal`` is the
    floor normal as seen from the camera, pointing from the floor towards the camera ("up").
    """

    ransac_threshold_m: float = 0.02
    ransac_iterations: int = 256
    ransac_sample_points: int = 4096
    refine_iterations: int = 2
    seed: int = 0
    # Image region (x0, y0, x1, y1) as fractions of width and height; None = whole image.
    region: tuple[float, float, float, float] | None = None
    expected_normal: tuple[float, float, float] = (0.0, -1.0, 0.0)
    max_tilt_deg: float = 35.0
    camera_height_range_m: tuple[float, float] = (0.3, 3.0)
    min_inlier_fraction: float = 0.05
    min_inliers: int = 500
    # Thesis § 4.1: the plane is estimated once per sequence; 0 keeps it static.
    reestimate_every_frames: int = 0
    # Re-fit when the cached plane explains fewer valid points than this fraction; 0 = never.
    reestimate_below_inlier_fraction: float = 0.0
    # [a, b, c, d] (a x + b y + c z + d = 0, camera frame) used by `edgeseg eval` for a frame
    # whose plane cannot be fitted; None = such frames are skipped (and listed in the report).
    fallback_plane: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        check_range("ransac_threshold_m", self.ransac_threshold_m, 1e-4, 1.0)
        check_range("ransac_iterations", self.ransac_iterations, 1, 100_000)
        check_range("ransac_sample_points", self.ransac_sample_points, 16, 10_000_000)
        check_range("refine_iterations", self.refine_iterations, 0, 20)
        check_range("seed", self.seed, 0, 2**32 - 1)
        if self.region is not None:
            x0, y0, x1, y1 = self.region
            if not (0.0 <= x0 < x1 <= 1.0 and 0.0 <= y0 < y1 <= 1.0):
                raise ConfigError(
                    "region: expected fractions (x0, y0, x1, y1) with 0 <= x0 < x1 <= 1 and "
                    f"0 <= y0 < y1 <= 1, got {list(self.region)}"
                )
        norm = math.sqrt(sum(v * v for v in self.expected_normal))
        if not norm > 1e-6:
            raise ConfigError(f"expected_normal: expected a non-zero vector, got "
                              f"{list(self.expected_normal)}")
        check_range("max_tilt_deg", self.max_tilt_deg, 0.0, 90.0)
        check_interval("camera_height_range_m", self.camera_height_range_m, 0.0, 100.0)
        check_range("min_inlier_fraction", self.min_inlier_fraction, 0.0, 1.0)
        check_range("min_inliers", self.min_inliers, 3, 10_000_000)
        check_range("reestimate_every_frames", self.reestimate_every_frames, 0, 10_000_000)
        check_range("reestimate_below_inlier_fraction",
                    self.reestimate_below_inlier_fraction, 0.0, 1.0)
        if self.fallback_plane is not None:
            a, b, c, d = self.fallback_plane
            if not (all(math.isfinite(v) for v in self.fallback_plane)
                    and math.sqrt(a * a + b * b + c * c) > 1e-6):
                raise ConfigError(f"fallback_plane: expected finite [a, b, c, d] with a non-zero "
                                  f"normal, got {list(self.fallback_plane)}")


@dataclass(frozen=True)
class EncodingConfig:
    """Depth encoding and network-input normalisation: the preprocessing spec.

    This section travels inside checkpoints and ONNX files so that training and the runtime
    rebuild exactly the same preprocessing. Values follow thesis § 4.1.
    """

    # "h": height only (RGB-H net, 1 channel); "hha": height, disparity, angle (3 channels).
    channels: Literal["h", "hha"] = "h"
    height_range_m: tuple[float, float] = (0.0, 5.0)
    # Horizontal disparity d = B·f / z (z in metres); mapped from disparity_range to 8 bit.
    disparity_bf: float = 120.0
    disparity_range: tuple[float, float] = (9.0, 60.0)
    angle_range_deg: tuple[float, float] = (0.0, 180.0)
    # Integral-image normals: box-filter side (px) and PCL's max depth change factor
    # (a neighbour difference larger than factor·z marks an edge: no normal there).
    normal_window_px: int = 9
    normal_max_depth_change: float = 0.05
    # Compute normals on every n-th pixel and upsample (1 = full resolution).
    normal_step_px: int = 2
    # Thesis § 4.1 "Inpainting": Navier–Stokes on a 0.25x image, radius 3 px.
    inpaint_scale: float = 0.25
    inpaint_radius_px: float = 3.0
    # Network input: 8-bit values minus these means (Caffe/VGG convention, RGB order).
    rgb_mean: tuple[float, float, float] = (123.68, 116.779, 103.939)
    depth_mean: tuple[float, float, float] = (127.5, 127.5, 127.5)

    def __post_init__(self) -> None:
        if self.channels not in ("h", "hha"):
            raise ConfigError(f"channels: expected 'h' or 'hha', got {self.channels!r}")
        check_interval("height_range_m", self.height_range_m, -100.0, 100.0)
        check_range("disparity_bf", self.disparity_bf, 1e-3, 1e6)
        check_interval("disparity_range", self.disparity_range, 0.0, 1e6)
        check_interval("angle_range_deg", self.angle_range_deg, 0.0, 180.0)
        check_range("normal_window_px", self.normal_window_px, 3, 99)
        if self.normal_window_px % 2 == 0:
            raise ConfigError(f"normal_window_px: expected an odd size, got {self.normal_window_px}")
        check_range("normal_max_depth_change", self.normal_max_depth_change, 1e-4, 10.0)
        check_range("normal_step_px", self.normal_step_px, 1, 8)
        check_range("inpaint_scale", self.inpaint_scale, 0.05, 1.0)
        check_range("inpaint_radius_px", self.inpaint_radius_px, 0.5, 50.0)
        for i, m in enumerate(self.rgb_mean + self.depth_mean):
            check_range("rgb_mean" if i < 3 else "depth_mean", m, 0.0, 255.0)

    @property
    def num_depth_channels(self) -> int:
        """Channels of the encoded depth image: 1 for "h", 3 for "hha"."""
        return ENCODING_CHANNELS[self.channels]


@dataclass(frozen=True)
class Profile:
    """A whole recipe: classes, ground plane, encoding, data, augmentation, balancing, model,
    CRF, training and the fine-tuning of compressed variants, one frozen section each."""

    name: str = "thesis"
    description: str = ""
    classes: ClassesConfig = field(default_factory=ClassesConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    encoding: EncodingConfig = field(default_factory=EncodingConfig)
    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    balance: BalanceConfig = field(default_factory=BalanceConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    crf: CRFConfig = field(default_factory=CRFConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    compress: CompressConfig = field(default_factory=CompressConfig)

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("-", "_").replace(".", "_").isidentifier():
            raise ConfigError(f"name: expected a short identifier like 'thesis', got {self.name!r}")

"""The ``model`` and ``crf`` profile sections: the network of thesis § 4.3–4.5 and its CRF.

Defaults are the final configuration (i) of thesis table A.1: VGG16 FCN-8s with L2-normalised
score fusion, RGB-H early fusion, CRF-RNN on top. ``profiles/net_a.yaml`` … ``net_i.yaml`` set
the other rows of the table. Checks that involve another section (``model.input`` against
``encoding.channels``, ``crf.use_height`` against ``model.input``) are ``check_combination``,
called by ``edgeseg.model.build_model_from_profile``, which sees the whole profile.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Literal

from edgeseg.config.checks import check_range
from edgeseg.errors import ConfigError

# Which classifier an index of ``score_scale_init`` belongs to: coarsest first.
SCORE_STRIDES = (32, 16, 8)


# The depth encoding each network input takes, and the channels of each encoding.
INPUT_ENCODING: dict[str, str | None] = {"rgb": None, "rgb_h": "h", "rgb_hha": "hha"}
ENCODING_CHANNELS: dict[str, int] = {"h": 1, "hha": 3}


@dataclass(frozen=True)
class ModelConfig:
    """The fully convolutional network (thesis § 2.2.3, § 4.3, § 4.4, fig. 4.8, fig. 4.14).

    input: "rgb" (3 channels), "rgb_h" (RGB + height over ground, 1 channel) or "rgb_hha"
        (RGB + HHA, a second stream). fusion: "none" for RGB; "early" for RGB-H (H pooled to
        each classifier's stride and concatenated to its features) and for RGB-HHA (fc7 of
        both streams concatenated); "late" for RGB-HHA (scores of two nets summed).
    depth_backbone: the HHA stream of late fusion, "vgg16" (config d) or "alexnet" (config e).
    fc6: "original" 7x7 x 4096 (fc7 4096) or "reduced" 3x3 x 1024 (fc7 1024, DeepLab-LargeFOV
        style) with ``fc6_dilation``.
    score_l2_norm: L2-normalise each stride's scores across classes and scale them by a learned
        per-class factor before fusing (eq. 4.9–4.10); ``score_scale_init`` = initial factors
        for the stride 32, 16 and 8 classifiers (the thesis: 100 for the coarsest).
    fc7_l2_norm: early RGB-HHA fusion only: L2-normalise each stream's fc7 before concatenation,
        learned per-channel scale initialised ``fc7_scale_init`` (config g, thesis § 4.4.3).
    width_multiplier: scales every hidden channel count (1.0 = VGG16); the graph is unchanged,
        so tests and CPU training use thin versions of the same network.
    init: "msra" or "xavier" for convolutions trained from scratch (biases 0; upsampling
        layers bilinear; classifiers Gaussian with ``classifier_init_std``).
    norm: "none" (the thesis's VGG16) or "batch": BatchNorm between every VGG16 convolution
        (fc6 and fc7 included) and its ReLU. Not in the thesis, which fine-tuned ImageNet
        weights; it helps thin nets trained from scratch (docs/training.md). Inference
        folds it into the convolutions; VGG16 streams only.
    """

    input: Literal["rgb", "rgb_h", "rgb_hha"] = "rgb_h"
    fusion: Literal["none", "early", "late"] = "early"
    depth_backbone: Literal["vgg16", "alexnet"] = "vgg16"
    fc6: Literal["original", "reduced"] = "original"
    fc6_dilation: int = 1
    dropout: float = 0.5
    score_l2_norm: bool = True
    score_scale_init: tuple[float, float, float] = (100.0, 10.0, 10.0)
    fc7_l2_norm: bool = False
    fc7_scale_init: float = 10.0
    learn_final_upsample: bool = True
    width_multiplier: float = 1.0
    init: Literal["msra", "xavier"] = "msra"
    classifier_init_std: float = 0.01
    norm: Literal["none", "batch"] = "none"

    def __post_init__(self) -> None:
        allowed = {"rgb": ("none",), "rgb_h": ("early",), "rgb_hha": ("early", "late")}
        if self.input not in allowed:
            raise ConfigError(f"input: expected one of {list(allowed)}, got {self.input!r}")
        if self.fusion not in allowed[self.input]:
            raise ConfigError(f"fusion: input {self.input!r} expects fusion in "
                              f"{list(allowed[self.input])}, got {self.fusion!r}")
        if self.depth_backbone != "vgg16" and not (self.input == "rgb_hha" and self.fusion == "late"):
            raise ConfigError(f"depth_backbone: {self.depth_backbone!r} expects input 'rgb_hha' with "
                              f"fusion 'late', got input {self.input!r} with fusion {self.fusion!r}")
        if self.fc7_l2_norm and not (self.input == "rgb_hha" and self.fusion == "early"):
            raise ConfigError(f"fc7_l2_norm: expects input 'rgb_hha' with fusion 'early', got "
                              f"input {self.input!r} with fusion {self.fusion!r}")
        if self.norm not in ("none", "batch"):
            raise ConfigError(f"norm: expected 'none' or 'batch', got {self.norm!r}")
        if self.norm == "batch" and self.depth_backbone == "alexnet":
            raise ConfigError("norm: 'batch' expects VGG16 streams, got depth_backbone 'alexnet' "
                              "(use norm: none)")
        check_range("fc6_dilation", self.fc6_dilation, 1, 16)
        if self.fc6 == "original" and self.fc6_dilation != 1:
            raise ConfigError(f"fc6_dilation: the original 7x7 fc6 expects dilation 1, got "
                              f"{self.fc6_dilation}; use fc6: reduced for a dilated fc6")
        check_range("dropout", self.dropout, 0.0, 0.95)
        for value in self.score_scale_init:
            check_range("score_scale_init", value, 1e-3, 1e4)
        check_range("fc7_scale_init", self.fc7_scale_init, 1e-3, 1e4)
        check_range("width_multiplier", self.width_multiplier, 1.0 / 256, 1.0)
        check_range("classifier_init_std", self.classifier_init_std, 0.0, 1.0)

    @property
    def fc_channels(self) -> int:
        """fc6/fc7 channels at full width: 4096 (original) or 1024 (reduced)."""
        return 4096 if self.fc6 == "original" else 1024

    @property
    def fc6_kernel(self) -> int:
        """fc6 kernel side: 7 (original) or 3 (reduced)."""
        return 7 if self.fc6 == "original" else 3


@dataclass(frozen=True)
class CRFConfig:
    """The fully connected CRF as an RNN (thesis § 2.3, eq. 2.10–2.12, § 4.4.2, § 4.5).

    Kernels (eq. 2.12): spatial Gaussian with ``theta_gamma_px``; bilateral with
    ``theta_alpha_px`` (position, full-resolution pixels) and ``theta_beta`` (colour, 8-bit
    units), plus height with ``theta_height`` (8-bit units of the encoded H) when
    ``use_height``. Messages are normalised averages (each kernel row sums to 1), so the
    weights (initialised 3 and 4, thesis § 4.4.2) scale averages of Q, as in pydensecrf.
    bilateral: "separable" (a horizontal then a vertical 1-D edge-aware pass) or "exact"
        (dense O(N²) kernel, for tests on tiny images).
    downsample: mean-field on a grid ``downsample`` times coarser (1 = full resolution); the
        final pairwise term is brought back with a colour-guided filter (radius
        ``guide_radius_px`` grid cells, regulariser ``guide_eps`` for colours in [0, 1]).
    """

    enabled: bool = True
    iterations_train: int = 5
    iterations_infer: int = 10
    spatial_weight_init: float = 3.0
    bilateral_weight_init: float = 4.0
    theta_alpha_px: float = 80.0
    theta_beta: float = 13.0
    theta_gamma_px: float = 3.0
    use_height: bool = False
    theta_height: float = 10.0
    bilateral: Literal["separable", "exact"] = "separable"
    downsample: int = 8
    guide_radius_px: int = 3
    guide_eps: float = 3e-4

    @property
    def grid_theta_gamma(self) -> float:
        """The spatial kernel's θγ on the mean-field grid, in grid cells."""
        return self.theta_gamma_px / self.downsample

    @property
    def grid_theta_alpha(self) -> float:
        """The bilateral kernel's θα on the mean-field grid, in grid cells."""
        return self.theta_alpha_px / self.downsample

    def __post_init__(self) -> None:
        check_range("iterations_train", self.iterations_train, 1, 50)
        check_range("iterations_infer", self.iterations_infer, 1, 50)
        check_range("spatial_weight_init", self.spatial_weight_init, 0.0, 100.0)
        check_range("bilateral_weight_init", self.bilateral_weight_init, 0.0, 100.0)
        check_range("theta_alpha_px", self.theta_alpha_px, 0.5, 10_000.0)
        check_range("theta_beta", self.theta_beta, 0.1, 1_000.0)
        check_range("theta_gamma_px", self.theta_gamma_px, 0.1, 1_000.0)
        check_range("theta_height", self.theta_height, 0.1, 1_000.0)
        if self.bilateral not in ("separable", "exact"):
            raise ConfigError(f"bilateral: expected 'separable' or 'exact', got {self.bilateral!r}")
        for name in ("downsample", "guide_radius_px", "iterations_train", "iterations_infer"):
            value = getattr(self, name)
            # Grid factors and counts: a float here (built in code, not from YAML) would only
            # fail later, deep in the CRF's upsampling.
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ConfigError(f"crf.{name}: expected an integer, got {value!r}")
        check_range("downsample", self.downsample, 1, 32)
        check_range("guide_radius_px", self.guide_radius_px, 1, 32)
        check_range("guide_eps", self.guide_eps, 1e-8, 1.0)


def check_combination(*, model: ModelConfig, crf: CRFConfig, depth_channels: int | None) -> None:
    """Raise ``ConfigError`` for options from different sections that do not go together."""
    want = INPUT_ENCODING[model.input]
    needed = None if want is None else ENCODING_CHANNELS[want]
    if needed is not None and depth_channels is not None and depth_channels != needed:
        raise ConfigError(f"model.input {model.input!r} expects encoding.channels {want!r} "
                          f"({needed} channel(s)), got {depth_channels} channel(s)")
    if crf.enabled and crf.use_height and model.input == "rgb":
        raise ConfigError("crf.use_height: expects a height input (model.input 'rgb_h' or "
                          "'rgb_hha'), got model.input 'rgb'")

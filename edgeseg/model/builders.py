"""Model builders: plain typed functions from the frozen config dataclasses to modules.

``build_model_from_profile(profile, seed=…)`` is the entry point; it checks the combinations
that span sections (``model.input`` vs ``encoding.channels``, ``crf.use_height`` vs
``model.input``) and raises ``ConfigError`` naming both sides.
"""

from __future__ import annotations

from torch import nn

from edgeseg.config.model import CRFConfig, ModelConfig, check_combination
from edgeseg.config.schema import Profile
from edgeseg.errors import ConfigError
from edgeseg.model.alexnet import AlexNetFCN32s
from edgeseg.model.crf import CRFRNN
from edgeseg.model.fcn import EarlyFusionFCN, FCN8s, LateFusionFCN
from edgeseg.model.initialization import init_weights
from edgeseg.model.net import SegmentationNet
from edgeseg.model.vgg import scaled


def _fc_channels(cfg: ModelConfig) -> int:
    return scaled(cfg.fc_channels, cfg.width_multiplier)


def build_fcn8s(*, config: ModelConfig, num_classes: int, in_channels: int = 3,
                height_channels: int = 0) -> FCN8s:
    """One VGG16 FCN-8s stream (``height_channels=1``: RGB-H early fusion, fig. 4.14)."""
    return FCN8s(in_channels=in_channels, num_classes=num_classes,
                 width_multiplier=config.width_multiplier, fc_channels=_fc_channels(config),
                 fc6_kernel=config.fc6_kernel, fc6_dilation=config.fc6_dilation,
                 dropout=config.dropout, height_channels=height_channels,
                 score_l2_norm=config.score_l2_norm, score_scale_init=config.score_scale_init,
                 learn_final_upsample=config.learn_final_upsample,
                 batch_norm=config.norm == "batch")


def build_fcn(*, config: ModelConfig, num_classes: int) -> nn.Module:
    """The FCN for ``config.input`` / ``config.fusion`` (thesis table A.1 rows)."""
    if config.input == "rgb":
        return build_fcn8s(config=config, num_classes=num_classes)
    if config.input == "rgb_h":
        return build_fcn8s(config=config, num_classes=num_classes, height_channels=1)
    if config.fusion == "early":
        return EarlyFusionFCN(num_classes=num_classes, width_multiplier=config.width_multiplier,
                              fc_channels=_fc_channels(config), fc6_kernel=config.fc6_kernel,
                              fc6_dilation=config.fc6_dilation, dropout=config.dropout,
                              score_l2_norm=config.score_l2_norm,
                              score_scale_init=config.score_scale_init,
                              fc7_l2_norm=config.fc7_l2_norm, fc7_scale_init=config.fc7_scale_init,
                              learn_final_upsample=config.learn_final_upsample,
                              batch_norm=config.norm == "batch")
    rgb_net = build_fcn8s(config=config, num_classes=num_classes)
    if config.depth_backbone == "alexnet":
        depth_net: nn.Module = AlexNetFCN32s(in_channels=3, num_classes=num_classes,
                                             width_multiplier=config.width_multiplier,
                                             dropout=config.dropout)
    else:
        depth_net = build_fcn8s(config=config, num_classes=num_classes)
    return LateFusionFCN(rgb_net, depth_net)


def build_crf(*, config: CRFConfig, num_classes: int) -> CRFRNN:
    """The CRF-RNN layer with the configured kernels and initial weights."""
    return CRFRNN(num_classes=num_classes, config=config)


def build_model(*, model: ModelConfig, crf: CRFConfig, num_classes: int,
                depth_channels: int | None = None, seed: int | None = 0) -> SegmentationNet:
    """FCN (+ CRF if ``crf.enabled``) with weights initialised per ``model.init``.

    depth_channels: channels of the encoded depth (``EncodingConfig.num_depth_channels``) to
    check against ``model.input``; None skips that check. seed: seeds the initialisation
    (None: torch's global generator).
    """
    check_combination(model=model, crf=crf, depth_channels=depth_channels)
    if num_classes < 2:
        raise ConfigError(f"classes.names: expected at least 2 classes, got {num_classes}")
    fcn = build_fcn(config=model, num_classes=num_classes)
    layer = build_crf(config=crf, num_classes=num_classes) if crf.enabled else None
    net = SegmentationNet(fcn=fcn, crf=layer, model_config=model, crf_config=crf,
                          num_classes=num_classes)
    init_weights(net, method=model.init, classifier_std=model.classifier_init_std, seed=seed)
    return net


def build_model_from_profile(profile: Profile, *, seed: int | None = 0) -> SegmentationNet:
    """``build_model`` with the profile's model, crf, class and encoding sections."""
    return build_model(model=profile.model, crf=profile.crf, num_classes=len(profile.classes.names),
                       depth_channels=profile.encoding.num_depth_channels, seed=seed)

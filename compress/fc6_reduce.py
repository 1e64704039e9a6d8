"""Reduced fc6 by decimation (Chen et al., DeepLab-LargeFOV; thesis ch. 5 "Runtime").

The original fc6 is a 7x7 convolution into 4096 channels (fc7: 4096 → 4096). DeepLab-LargeFOV
subsampled it to 3x3 taps and 1024 channels and recovered the 7x7 field of view with a
dilated kernel: taps 0, 3, 6 of each axis with dilation 3 cover the original 7x7 window.
Here every ``ratio``-th fc6 filter is kept (ratio = 4096/1024 at any width multiplier), fc7
keeps the same channels in and out, score_fr keeps the matching fc7 columns and its height
column. fc7 and score_fr see a quarter of their inputs, so their kept weights are scaled by
``ratio`` to keep the expected pre-activation the same (BatchNorm's running statistics of fc7
then still roughly apply); brief fine-tuning (``edgeseg.compress.finetune``) does the rest.
"""

from __future__ import annotations

from dataclasses import replace

import torch

from edgeseg.config.schema import Profile
from edgeseg.errors import InputError
from edgeseg.model import build_model_from_profile
from edgeseg.model.fcn import FCN8s

# The decimated taps of a 7x7 kernel and the dilation that keeps its field of view.
TAPS, DILATION = (0, 3, 6), 3


def reduced_profile(profile: Profile) -> Profile:
    """The profile of the reduced-fc6 network (``fc6: reduced``, dilation 3)."""
    return replace(profile, model=replace(profile.model, fc6="reduced", fc6_dilation=DILATION))


@torch.no_grad()
def reduce_fc6(net: torch.nn.Module, profile: Profile) -> tuple[torch.nn.Module, Profile]:
    """A new ``SegmentationNet`` with fc6 3x3 (dilation 3) and 1/4 of the fc channels, its
    weights decimated from ``net``'s original 7x7 fc6 (``net`` is not changed); and its profile.

    Raises ``InputError`` unless ``net`` is an FCN-8s (RGB or RGB-H) with the original fc6.
    """
    if profile.model.fc6 != "original" or not isinstance(net.fcn, FCN8s):
        raise InputError(f"fc6-reduced: expected an FCN-8s (RGB or RGB-H) with the original 7x7 "
                         f"fc6, got fc6 {profile.model.fc6!r} on {type(net.fcn).__name__}")
    small_profile = reduced_profile(profile)
    small = build_model_from_profile(small_profile, seed=0)
    state = net.state_dict()
    old_c = net.fcn.head.fc6.out_channels
    new_c = small.fcn.head.fc6.out_channels
    ratio = old_c // new_c
    keep = torch.arange(new_c) * ratio
    taps = torch.tensor(TAPS)
    out = dict(state)
    w6 = state["fcn.head.fc6.weight"]
    out["fcn.head.fc6.weight"] = w6[keep][:, :, taps][:, :, :, taps].clone()
    out["fcn.head.fc6.bias"] = state["fcn.head.fc6.bias"][keep].clone()
    out["fcn.head.fc7.weight"] = state["fcn.head.fc7.weight"][keep][:, keep].clone() * ratio
    out["fcn.head.fc7.bias"] = state["fcn.head.fc7.bias"][keep].clone()
    for bn in ("bn6", "bn7"):
        for name in ("weight", "bias", "running_mean", "running_var"):
            key = f"fcn.head.{bn}.{name}"
            if key in state:
                out[key] = state[key][keep].clone()
    w_score = state["fcn.decoder.score_fr.weight"]
    extra = w_score.shape[1] - old_c  # the height column(s) of RGB-H early fusion
    out["fcn.decoder.score_fr.weight"] = torch.cat(
        [w_score[:, keep] * ratio, w_score[:, old_c:old_c + extra]], dim=1).clone()
    small.load_state_dict(out)
    return small.eval(), small_profile

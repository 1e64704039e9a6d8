"""The three training stages of thesis § 4.5 and how one stage's weights start the next.

- ``rgb``: the profile's FCN with colour input only (``model.input: rgb``), no CRF;
- ``rgbh``: the profile's network (RGB-H or RGB-HHA) without the CRF; from an RGB net its
  weights are transplanted (``transplant_rgb_to_rgbh``: the classifiers grow a height column);
- ``crf``: the profile's network with the CRF-RNN, fine-tuned end to end; the FCN's weights
  come from the ``rgbh`` net, the CRF starts at its configured initial weights.

Each stage's network is described by a profile of its own (``stage_profile``): that is what
its checkpoints carry, so ``edgeseg eval`` rebuilds the right net from any stage.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

import torch

from edgeseg.config.schema import Profile
from edgeseg.config.train import STAGE_ORDER
from edgeseg.errors import InputError
from edgeseg.model.net import SegmentationNet
from edgeseg.model.transfer import (
    read_class_map,
    transfer_classifier_weights,
    transplant_rgb_to_rgbh,
)
from edgeseg.model.weights import check_state_dict, load_vgg16_weights, load_weights


def stage_profile(profile: Profile, stage: str) -> Profile:
    """The profile whose ``model``/``crf`` sections describe stage ``stage``'s network and
    whose ``train`` section is the stage's recipe (``TrainConfig.for_stage``)."""
    if stage not in STAGE_ORDER:
        raise InputError(f"stage: expected one of {list(STAGE_ORDER)}, got {stage!r}")
    profile = replace(profile, train=profile.train.for_stage(stage))
    if stage == "rgb":
        model = replace(profile.model, input="rgb", fusion="none", depth_backbone="vgg16",
                        fc7_l2_norm=False)
        return replace(profile, model=model, crf=replace(profile.crf, enabled=False, use_height=False))
    if stage == "rgbh":
        return replace(profile, crf=replace(profile.crf, enabled=False))
    return replace(profile, crf=replace(profile.crf, enabled=True))


def chain_problems(profile: Profile, stages: Sequence[str]) -> list[str]:
    """What stops ``stages`` from chaining for this profile (empty list: they chain)."""
    problems = []
    order = [STAGE_ORDER.index(s) for s in stages if s in STAGE_ORDER]
    unknown = [s for s in stages if s not in STAGE_ORDER]
    if unknown:
        problems.append(f"stages: expected names from {list(STAGE_ORDER)}, got {unknown}")
    if order != sorted(set(order)):
        problems.append(f"stages: expected each stage once, in the order {list(STAGE_ORDER)}, got "
                        f"{list(stages)}")
    names = list(stages)
    if "rgbh" in names and profile.model.input == "rgb":
        problems.append("stage rgbh: expects a depth input (model.input 'rgb_h' or 'rgb_hha'), got "
                        "model.input 'rgb'; train the rgb and crf stages only")
    for a, b in zip(names, names[1:]):
        if (a, b) == ("rgb", "rgbh") and profile.model.input != "rgb_h":
            problems.append(f"stages rgb → rgbh: the transplant expects model.input 'rgb_h', got "
                            f"{profile.model.input!r} (start the chain at rgbh instead)")
        if (a, b) == ("rgb", "crf") and profile.model.input != "rgb":
            problems.append(f"stages rgb → crf: an RGB net cannot start the {profile.model.input!r} "
                            "net with a CRF; put rgbh between them")
    if "crf" in names and not profile.crf.enabled:
        problems.append("stage crf: expects crf.enabled true, got false (drop the crf stage or "
                        "set crf.enabled=true)")
    return problems


def initialize_from(net: SegmentationNet, state: Mapping[str, torch.Tensor], *, stage: str,
                    height_init_std: float, seed: int, what: str) -> str:
    """Load ``state`` into stage ``stage``'s ``net`` the one way that fits; returns how.

    Tried in order: the same architecture (exact keys and shapes); an RGB net into the RGB-H
    net (transplant, stage rgbh); the FCN without CRF into the net with CRF (stage crf); the
    FCN of a net with CRF into the net without (its CRF tensors unused). None fits →
    ``InputError`` listing, for each way, what does not match.
    """
    attempts = []
    try:
        load_weights(net, state, what=what)
        return "same architecture"
    except InputError as err:
        attempts.append(f"as the same network: {err}")
    if stage == "rgbh" and net.model_config.input == "rgb_h":
        try:
            transplant_rgb_to_rgbh(net, state, height_init_std=height_init_std, seed=seed)
            return "RGB → RGB-H transplant"
        except InputError as err:
            attempts.append(f"as an RGB net to transplant: {err}")
    if net.crf is not None:
        expected = {k: v for k, v in net.state_dict().items() if not k.startswith("crf.")}
        try:
            check_state_dict(expected, state, what=f"{what} (FCN without CRF)")
            net.load_state_dict(dict(state), strict=False)
            return "FCN weights, CRF at its initial values"
        except InputError as err:
            attempts.append(f"as the FCN without CRF: {err}")
    crf_keys = [k for k in state if k.startswith("crf.")]
    if net.crf is None and crf_keys:
        # A trained net with CRF (e.g. the bundled model) starting a longer rgbh stage: its FCN
        # is what this stage trains; the crf stage after it learns its CRF again from the
        # profile's initial values, as it would after any rgbh stage.
        fcn = {k: v for k, v in state.items() if not k.startswith("crf.")}
        try:
            load_weights(net, fcn, what=f"{what} (its FCN, without {len(crf_keys)} CRF tensors)")
            return f"the FCN of a net with CRF ({len(crf_keys)} CRF tensors not used)"
        except InputError as err:
            attempts.append(f"as the FCN of a net with CRF: {err}")
    raise InputError(f"{what}: expected weights of the {stage} network or of the stage before it, "
                     "got another architecture:\n  " + "\n  ".join(attempts))


def initialize_from_file(net: SegmentationNet, state: Mapping[str, torch.Tensor], path: str, *,
                         stage: str, height_init_std: float, seed: int,
                         class_map: str | None = None,
                         class_names: Sequence[str] = ()) -> str:
    """``--init FILE``: a torchvision VGG16 state dict (ImageNet weights, thesis § 4.4.1), a
    model trained on other classes (with ``class_map``: "full weight transfer", a class map
    YAML path or ``voc`` for the bundled PASCAL VOC map; ``class_names`` are the net's
    classes), or any state dict ``initialize_from`` accepts; returns how it was loaded."""
    if class_map is not None:
        mapping = read_class_map(None if class_map == "voc" else class_map)
        copied = transfer_classifier_weights(net, state, class_map=mapping,
                                             target_classes=tuple(class_names))
        pairs = ", ".join(f"{t}←{s}" for t, s in copied.items())
        return f"full weight transfer through class map {class_map} ({pairs})"
    if "features.0.weight" in state and "classifier.0.weight" in state:
        load_vgg16_weights(net, path)
        return "torchvision VGG16 weights into the VGG16 streams"
    return initialize_from(net, state, stage=stage, height_init_std=height_init_std, seed=seed,
                           what=f"--init {path}")

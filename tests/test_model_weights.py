"""Weight import and transfer: torchvision-format VGG16 files (written here, width-scaled),
decimated fc6, full weight transfer through the class map, RGB→RGB-H transplant, and errors
that list mismatching keys."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from edgeseg.config.model import CRFConfig, ModelConfig
from edgeseg.errors import InputError
from edgeseg.model import build_model
from edgeseg.model.transfer import read_class_map, transfer_classifier_weights, transplant_rgb_to_rgbh
from edgeseg.model.vgg import CONV_NAMES, TORCHVISION_CONV_INDEX, VGG16_STAGES, scaled
from edgeseg.model.weights import (
    load_state_dict_file,
    load_vgg16_weights,
    load_weights,
    reduce_fc6_state,
)

WIDTH = 0.03125
NAMES = ("ground", "pallet", "person", "forklift", "marker", "void")


def torchvision_vgg16_state(width: float, seed: int = 0) -> dict[str, torch.Tensor]:
    """A state dict with torchvision's VGG16 key names and (width-scaled) shapes."""
    g = torch.Generator().manual_seed(seed)
    state, previous = {}, 3
    widths = [scaled(c, width) for _, n, c in VGG16_STAGES for _ in range(n)]
    for name, out in zip(CONV_NAMES, widths):
        i = TORCHVISION_CONV_INDEX[name]
        state[f"features.{i}.weight"] = torch.randn(out, previous, 3, 3, generator=g)
        state[f"features.{i}.bias"] = torch.randn(out, generator=g)
        previous = out
    fc = scaled(4096, width)
    state["classifier.0.weight"] = torch.randn(fc, previous * 49, generator=g)
    state["classifier.0.bias"] = torch.randn(fc, generator=g)
    state["classifier.3.weight"] = torch.randn(fc, fc, generator=g)
    state["classifier.3.bias"] = torch.randn(fc, generator=g)
    state["classifier.6.weight"] = torch.randn(1000, fc, generator=g)
    state["classifier.6.bias"] = torch.randn(1000, generator=g)
    return state


def net(**model) -> torch.nn.Module:
    cfg = ModelConfig(**{"input": "rgb", "fusion": "none", "width_multiplier": WIDTH, **model})
    return build_model(model=cfg, crf=CRFConfig(), num_classes=len(NAMES))


def test_vgg16_import_copies_convs_and_reshapes_fc(tmp_path: Path) -> None:
    state = torchvision_vgg16_state(WIDTH)
    path = tmp_path / "vgg16.pth"
    torch.save(state, path)
    rgbh = net(input="rgb_h", fusion="early")
    loaded = load_vgg16_weights(rgbh, path)
    feats, head = rgbh.fcn.features, rgbh.fcn.head
    assert "conv5_3.weight" in loaded and "fc7.bias" in loaded
    torch.testing.assert_close(feats.conv3_2.weight, state["features.12.weight"])
    torch.testing.assert_close(head.fc6.weight, state["classifier.0.weight"].reshape(128, 16, 7, 7))
    torch.testing.assert_close(head.fc7.weight[:, :, 0, 0], state["classifier.3.weight"])
    # reduced fc6: 3x3 x (1024·width) decimated from the same file (taps 0, 3, 6; every 4th)
    reduced = net(fc6="reduced", fc6_dilation=3)
    load_vgg16_weights(reduced, path)
    w = state["classifier.0.weight"].reshape(128, 16, 7, 7)[::4][:, :, ::3, ::3]
    torch.testing.assert_close(reduced.fcn.head.fc6.weight, w)
    torch.testing.assert_close(reduced.fcn.head.fc7.weight[:, :, 0, 0],
                               state["classifier.3.weight"][::4, ::4])
    # both streams of a two-stream net get the weights
    two = net(input="rgb_hha", fusion="early")
    load_vgg16_weights(two, path)
    torch.testing.assert_close(two.fcn.depth_features.conv1_1.weight, state["features.0.weight"])


def test_mismatched_files_give_errors_listing_keys(tmp_path: Path) -> None:
    path = tmp_path / "wide.pth"
    torch.save(torchvision_vgg16_state(2 * WIDTH), path)
    with pytest.raises(InputError, match=r"shape mismatches \[conv1_1.bias: expected \(2,\), got \(4,\)"):
        load_vgg16_weights(net(), path)
    partial = torchvision_vgg16_state(WIDTH)
    del partial["features.28.bias"]
    torch.save(partial, path)
    with pytest.raises(InputError, match=r"missing \[features.28.bias\]"):
        load_vgg16_weights(net(), path)
    target = net()
    state = dict(target.state_dict())
    state["extra.weight"] = torch.zeros(1)
    state.pop("fcn.decoder.score_fr.bias")
    with pytest.raises(InputError, match=r"missing keys \[fcn.decoder.score_fr.bias\]; unexpected "
                                         r"keys \[extra.weight\]"):
        load_weights(target, state)


def test_loading_never_runs_pickled_code(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    torch.save({"weights": torch.zeros(2), "payload": Path("/tmp")}, path)  # not a tensor type
    with pytest.raises(InputError, match="expected a tensors-only torch file"):
        load_state_dict_file(path)
    with pytest.raises(InputError, match="missing path"):
        load_state_dict_file(tmp_path / "nothing.pt")


def test_a_checkpoint_with_a_weight_average_gives_the_average(tmp_path) -> None:
    # What --init takes from RUN/<stage>/last.pt: the EMA the run validated, not the raw step.
    from edgeseg.config import load_profile
    from edgeseg.train.checkpoint import save_checkpoint

    raw = {"w": torch.zeros(3), "b": torch.ones(1)}
    average = {"w": torch.full((3,), 0.5), "b": torch.full((1,), 2.0)}
    path = tmp_path / "last.pt"
    save_checkpoint(path, profile=load_profile("edge"), model=raw, step=7, ema=average)
    loaded = load_state_dict_file(path)
    assert set(loaded) == {"w", "b"}
    assert all(torch.equal(loaded[k], average[k]) for k in average)
    plain = tmp_path / "plain.pt"
    save_checkpoint(plain, profile=load_profile("edge"), model=raw, step=7)
    assert all(torch.equal(load_state_dict_file(plain)[k], raw[k]) for k in raw)


def test_full_weight_transfer_through_class_map() -> None:
    class_map = read_class_map()
    assert class_map.mapping == {"person": "person", "void": "background",
                                 "pallet": "diningtable", "forklift": "car"}
    cfg = ModelConfig(input="rgb", fusion="none", width_multiplier=WIDTH)
    torch.manual_seed(1)
    source = build_model(model=cfg, crf=CRFConfig(), num_classes=21, seed=1)
    with torch.no_grad():
        source.crf.compatibility.copy_(torch.randn(21, 21))
        for norm in source.fcn.decoder.norms:
            norm.scale.copy_(torch.rand(21) * 50)
    target = build_model(model=cfg, crf=CRFConfig(), num_classes=6, seed=2)
    fresh = {k: v.clone() for k, v in target.state_dict().items()}
    transfer_classifier_weights(target, source.state_dict(), class_map=class_map, target_classes=NAMES)
    src, dst = source.state_dict(), target.state_dict()
    voc = class_map.source_classes
    for t_name, s_name in class_map.mapping.items():
        t, s = NAMES.index(t_name), voc.index(s_name)
        for key in ("fcn.decoder.score_fr.weight", "fcn.decoder.score_pool3.bias",
                    "fcn.decoder.norms.0.scale", "crf.bilateral_weight"):
            torch.testing.assert_close(dst[key][t], src[key][s])
    p, v, s_p, s_v = NAMES.index("person"), NAMES.index("void"), voc.index("person"), 0
    assert dst["crf.compatibility"][p, v] == src["crf.compatibility"][s_p, s_v]
    for unmapped in ("ground", "marker"):  # random rows stay as initialised
        i = NAMES.index(unmapped)
        key = "fcn.decoder.score_fr.weight"
        torch.testing.assert_close(dst[key][i], fresh[key][i])
    torch.testing.assert_close(dst["fcn.features.conv4_2.weight"], src["fcn.features.conv4_2.weight"])
    other = build_model(model=ModelConfig(input="rgb", fusion="none", width_multiplier=2 * WIDTH),
                        crf=CRFConfig(), num_classes=21)
    with pytest.raises(InputError, match=r"shapes \[fcn.decoder.score_fr.weight: expected \(21, 128, 1, 1\)"):
        transfer_classifier_weights(target, other.state_dict(), class_map=class_map, target_classes=NAMES)


def test_rgb_to_rgbh_transplant_starts_as_the_rgb_net() -> None:
    rgb = net(score_l2_norm=True)
    rgbh = net(input="rgb_h", fusion="early", score_l2_norm=True)
    grown = transplant_rgb_to_rgbh(rgbh, rgb.state_dict(), height_init_std=0.0)
    assert sorted(k.rsplit(".", 2)[-2] for k in grown) == ["score_fr", "score_pool3", "score_pool4"]
    x, h = torch.randn(1, 3, 40, 52) * 40, torch.randn(1, 1, 40, 52) * 40
    with torch.no_grad():
        torch.testing.assert_close(rgbh.eval()(x, h), rgb.eval()(x), atol=1e-4, rtol=1e-4)
    small = transplant_rgb_to_rgbh(rgbh, rgb.state_dict(), height_init_std=1e-3)
    column = rgbh.state_dict()[small[0]][:, -1]
    assert 0 < column.abs().max() < 1e-2
    with pytest.raises(InputError, match="unexpected"):
        transplant_rgb_to_rgbh(rgbh, {**rgb.state_dict(), "bogus": torch.zeros(1)})


def test_reduced_fc6_state_loads_into_reduced_net() -> None:
    for model in ({}, {"input": "rgb_h", "fusion": "early"}, {"input": "rgb_hha", "fusion": "early",
                                                               "fc7_l2_norm": True}):
        original = net(**model)
        reduced = net(**model, fc6="reduced", fc6_dilation=3)
        state = reduce_fc6_state(original.state_dict(), fc_channels=32, fc6_kernel=3)
        load_weights(reduced, state)
        kept = torch.arange(0, 128, 4)
        prefix = "fcn.rgb_head." if "fc7_l2_norm" in model else "fcn.head."
        torch.testing.assert_close(reduced.state_dict()[prefix + "fc7.bias"],
                                   original.state_dict()[prefix + "fc7.bias"][kept])

"""Every net configuration (a)–(i) of thesis table A.1, at tiny width: shapes for odd input
sizes, gradients to every learnable parameter, a tiny overfit run; building blocks; errors."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from edgeseg.config.loader import load_profile
from edgeseg.config.model import CRFConfig, ModelConfig
from edgeseg.errors import ConfigError, InputError
from edgeseg.model import build_model, build_model_from_profile
from edgeseg.model.layers import L2NormScale, bilinear_upsampler, pool_to_stride

CONFIGS = "abcdefghi"
TINY = ["model.width_multiplier=0.03125", "crf.iterations_train=2", "crf.iterations_infer=2"]


def tiny_net(letter: str):
    profile = load_profile(f"net_{letter}", TINY)
    torch.manual_seed(0)
    return profile, build_model_from_profile(profile)


def inputs(net, h: int, w: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    rgb = torch.randn(1, 3, h, w, generator=g) * 40
    depth = torch.randn(1, net.depth_channels, h, w, generator=g) * 40 if net.depth_channels else None
    return rgb, depth


def test_profiles_follow_table_a1() -> None:
    rows = {letter: load_profile(f"net_{letter}") for letter in CONFIGS}
    table = {  # input, L2 (score or fc7), fusion, CRF — thesis table A.1
        "a": ("rgb", False, "none", False), "b": ("rgb", True, "none", False),
        "c": ("rgb", True, "none", True), "d": ("rgb_hha", True, "late", False),
        "e": ("rgb_hha", False, "late", False), "f": ("rgb_hha", False, "early", False),
        "g": ("rgb_hha", True, "early", False), "h": ("rgb_h", True, "early", False),
        "i": ("rgb_h", True, "early", True)}
    for letter, (kind, l2, fusion, crf) in table.items():
        p = rows[letter]
        assert (p.model.input, p.model.score_l2_norm or p.model.fc7_l2_norm, p.model.fusion,
                p.crf.enabled) == (kind, l2, fusion, crf), letter
    assert rows["e"].model.depth_backbone == "alexnet"
    assert rows["i"].model == load_profile("thesis").model


@pytest.mark.parametrize("letter", CONFIGS)
def test_config_shapes_gradients_and_overfit(letter: str) -> None:
    profile, net = tiny_net(letter)
    net.eval()
    for h, w in ((37, 45), (33, 29)):
        rgb, depth = inputs(net, h, w)
        with torch.no_grad():
            assert net(rgb, depth).shape == (1, 6, h, w)
    # gradients reach every learnable parameter (classifiers, L2 scales, CRF weights, μ …)
    net.train()
    rgb, depth = inputs(net, 35, 41, seed=1)
    target = torch.randint(0, 6, (1, 35, 41), generator=torch.Generator().manual_seed(2))
    F.cross_entropy(net(rgb, depth), target).backward()
    for name, param in net.named_parameters():
        if param.requires_grad:
            assert param.grad is not None and torch.isfinite(param.grad).all(), name
            assert param.grad.abs().sum() > 0, name
    frozen = {n for n, p in net.named_parameters() if not p.requires_grad}
    assert frozen and all("upscore2" in n or "upscore_pool4" in n for n in frozen)
    # a tiny overfit run: the loss on one image goes down
    net.zero_grad()
    labels = torch.zeros(1, 35, 41, dtype=torch.long)
    labels[:, :, 20:] = 3
    labels[:, 25:, :] = 1
    optimiser = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=3e-3)
    net.eval()  # no dropout noise: the point is that the graph learns
    losses = []
    for _ in range(25):
        optimiser.zero_grad()
        loss = F.cross_entropy(net(rgb, depth), labels)
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] < 0.6 * losses[0], losses


def test_bilinear_upsampler_matches_interpolate_inside() -> None:
    x = torch.randn(1, 2, 6, 7)
    for factor in (2, 8):
        up = bilinear_upsampler(2, factor, learnable=False)(x)
        assert up.shape == (1, 2, 6 * factor, 7 * factor)
        ref = F.interpolate(x, scale_factor=factor, mode="bilinear", align_corners=False)
        m = factor  # the outermost factor/2 pixels differ: zero padding vs replicated border
        torch.testing.assert_close(up[..., m:-m, m:-m], ref[..., m:-m, m:-m], atol=1e-5, rtol=0)


def test_l2_norm_scale_and_height_pooling() -> None:
    layer = L2NormScale(3, 100.0)
    x = torch.tensor([[[[3.0]], [[0.0]], [[4.0]]]])
    torch.testing.assert_close(layer(x), torch.tensor([[[[60.0]], [[0.0]], [[80.0]]]]))
    h = torch.arange(10 * 11, dtype=torch.float32).reshape(1, 1, 10, 11)
    pooled = pool_to_stride(h, 8)
    assert pooled.shape == (1, 1, 2, 2)
    assert pooled[0, 0, 1, 1] == h[0, 0, 8:, 8:].mean()  # partial cell: mean of valid pixels


def test_fc6_variants_and_width() -> None:
    reduced = build_model(model=ModelConfig(input="rgb", fusion="none", fc6="reduced", fc6_dilation=3,
                                            width_multiplier=0.0625), crf=CRFConfig(enabled=False),
                          num_classes=6)
    fc6 = reduced.fcn.head.fc6
    assert (fc6.kernel_size, fc6.dilation, fc6.out_channels) == ((3, 3), (3, 3), 64)
    full = build_model(model=ModelConfig(input="rgb", fusion="none", width_multiplier=0.0625),
                       crf=CRFConfig(enabled=False), num_classes=6)
    assert (full.fcn.head.fc6.kernel_size, full.fcn.head.fc6.out_channels) == ((7, 7), 256)
    assert full.fcn.features.conv1_1.out_channels == 4 and full.fcn.features.conv5_3.out_channels == 32
    with torch.no_grad():
        assert reduced(torch.randn(1, 3, 50, 70)).shape == (1, 6, 50, 70)


def test_config_combinations_that_do_not_go_together() -> None:
    with pytest.raises(ConfigError, match="fusion: input 'rgb' expects fusion in"):
        ModelConfig(input="rgb", fusion="early")
    with pytest.raises(ConfigError, match="fc7_l2_norm: expects input 'rgb_hha' with fusion 'early'"):
        ModelConfig(input="rgb_h", fusion="early", fc7_l2_norm=True)
    with pytest.raises(ConfigError, match="depth_backbone: 'alexnet' expects .*fusion 'late'"):
        ModelConfig(input="rgb_hha", fusion="early", depth_backbone="alexnet")
    with pytest.raises(ConfigError, match="fc6_dilation"):
        ModelConfig(fc6="original", fc6_dilation=2)
    with pytest.raises(ConfigError, match=r"model.input 'rgb_h' expects encoding.channels 'h'.*got 3"):
        load_profile("thesis", ["encoding.channels=hha"]) and build_model_from_profile(
            load_profile("thesis", ["encoding.channels=hha"]))
    with pytest.raises(ConfigError, match=r"crf.use_height: .*got model.input 'rgb'"):
        build_model_from_profile(load_profile("net_c", ["crf.use_height=true"]))
    with pytest.raises(ConfigError, match="model.fusion"):
        load_profile("thesis", ["model.fusion=late"])


def test_bad_inputs_name_both_sides() -> None:
    _, net = tiny_net("h")
    rgb, depth = inputs(net, 20, 24)
    with pytest.raises(InputError, match=r"rgb: expected \(N, 3, H, W\).*got \(1, 4, 20, 24\)"):
        net(torch.randn(1, 4, 20, 24), depth)
    with pytest.raises(InputError, match=r"depth: model.input 'rgb_h' expects \(N, 1, H, W\).*got None"):
        net(rgb)
    with pytest.raises(InputError, match=r"expects 1 channel\(s\), got shape \(1, 3, 20, 24\)"):
        net(rgb, torch.randn(1, 3, 20, 24))
    with pytest.raises(InputError, match=r"\(1, 1, 20, 24\) to match rgb \(1, 3, 20, 24\), got "
                                         r"\(1, 1, 19, 24\)"):
        net(rgb, depth[:, :, :19])
    _, rgb_net = tiny_net("b")
    with pytest.raises(InputError, match="model.input 'rgb' expects no depth"):
        rgb_net(rgb, depth)

"""BatchNorm nets (``model.norm: batch``) and the Adam optimiser (``train.optimizer: adam``):
the two departures of the from-scratch edge profiles from the thesis recipe."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from edgeseg.config.loader import load_profile
from edgeseg.config.model import CRFConfig, ModelConfig
from edgeseg.config.train import StageConfig, TrainConfig
from edgeseg.errors import ConfigError, InputError
from edgeseg.export.onnx_graph import export_onnx, verify_onnx
from edgeseg.model import build_model, build_model_from_profile
from edgeseg.model.transfer import transplant_rgb_to_rgbh
from edgeseg.model.weights import load_vgg16_weights
from edgeseg.train.optim import build_optimizer

SMALL = ["model.width_multiplier=0.0625", "model.norm=batch"]


def test_batch_norm_sits_between_every_convolution_and_its_relu() -> None:
    net = build_model_from_profile(load_profile("edge", SMALL))
    keys = net.state_dict().keys()
    bn_means = [k for k in keys if k.endswith("running_mean")]
    # 13 VGG16 convolutions + fc6 + fc7
    assert len(bn_means) == 15 and "fcn.features.bn3_2.running_mean" in keys
    assert "fcn.head.bn6.weight" in keys and "fcn.head.bn7.weight" in keys
    plain = build_model_from_profile(load_profile("edge", ["model.width_multiplier=0.0625",
                                                           "model.norm=none"]))
    assert not any("bn" in k for k in plain.state_dict())
    # A training step moves the running statistics; eval mode then uses them.
    g = torch.Generator().manual_seed(0)
    rgb, depth = torch.randn(2, 3, 40, 56, generator=g) * 50, torch.randn(2, 1, 40, 56, generator=g) * 50
    before = net.fcn.features.bn1_1.running_mean.clone()
    net.train()
    scores = net(rgb, depth)
    F.cross_entropy(scores, torch.zeros(2, 40, 56, dtype=torch.long)).backward()
    assert not torch.equal(before, net.fcn.features.bn1_1.running_mean)
    assert net.fcn.features.bn1_1.weight.grad is not None
    net.eval()
    with torch.no_grad():
        assert torch.equal(net(rgb[:1], depth[:1]), net(rgb[:1], depth[:1]))  # no batch statistics


def test_batch_norm_net_exports_to_onnx_and_matches_torch(tmp_path: Path) -> None:
    profile = load_profile("edge", SMALL)
    net = build_model_from_profile(profile)
    net.train()
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():  # non-trivial running statistics
        for _ in range(3):
            net(torch.randn(2, 3, 48, 64, generator=g) * 50, torch.randn(2, 1, 48, 64, generator=g) * 50)
    path = export_onnx(net.eval(), profile, tmp_path / "bn.onnx").path
    parity = verify_onnx(path, net, torch.randn(1, 3, 90, 160, generator=g) * 50,
                         torch.randn(1, 1, 90, 160, generator=g) * 50)
    assert parity.max_abs_diff < 1e-3 and parity.argmax_agreement >= 0.999, parity


def test_rgb_to_rgbh_transplant_carries_the_batch_norm_statistics() -> None:
    rgb_net = build_model_from_profile(load_profile("edge", SMALL + ["model.input=rgb",
                                                                     "model.fusion=none"]))
    with torch.no_grad():
        rgb_net.fcn.features.bn2_1.running_var.fill_(3.0)
    rgbh_net = build_model_from_profile(load_profile("edge", SMALL))
    transplant_rgb_to_rgbh(rgbh_net, rgb_net.state_dict())
    assert torch.equal(rgbh_net.fcn.features.bn2_1.running_var, torch.full_like(
        rgbh_net.fcn.features.bn2_1.running_var, 3.0))


def test_norm_option_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="norm: expected 'none' or 'batch', got 'layer'"):
        ModelConfig(norm="layer")
    with pytest.raises(ConfigError, match="norm: 'batch' expects VGG16 streams"):
        ModelConfig(input="rgb_hha", fusion="late", depth_backbone="alexnet", norm="batch")
    with pytest.raises(ConfigError, match="norm"):
        load_profile("edge", ["model.norm=group"])
    net = build_model(model=ModelConfig(input="rgb", fusion="none", width_multiplier=0.03125,
                                        norm="batch"), crf=CRFConfig(), num_classes=6)
    with pytest.raises(InputError, match="expected a net with model.norm 'none'"):
        load_vgg16_weights(net, tmp_path / "never_read.pt")


def test_adam_option_builds_adamw_with_decay_on_kernels_only() -> None:
    net = build_model_from_profile(load_profile("edge", SMALL))
    optimizer = build_optimizer(net, train=TrainConfig(optimizer="adam", momentum=0.8,
                                                       weight_decay=1e-4),
                                stage=StageConfig(10, 2e-3))
    assert isinstance(optimizer, torch.optim.AdamW)
    decay, no_decay, crf = optimizer.param_groups  # the CRF has its own group (issue 14)
    assert decay["weight_decay"] == 1e-4 and no_decay["weight_decay"] == 0.0
    assert crf["weight_decay"] == 0.0 and crf["lr"] == 2e-3  # crf_lr_multiplier 1 in "edge"
    assert {id(p) for p in crf["params"]} == {id(p) for p in net.crf.parameters()}
    assert decay["betas"] == (0.8, 0.999) and decay["lr"] == 2e-3
    assert all(p.dim() > 1 for p in decay["params"])  # BatchNorm scales and biases: no decay
    assert any(p is net.fcn.features.bn1_1.weight for p in no_decay["params"])
    sgd = build_optimizer(net, train=TrainConfig(), stage=StageConfig(10, 1e-4))
    assert type(sgd) is torch.optim.SGD
    with pytest.raises(ConfigError, match="optimizer: expected 'sgd' or 'adam', got 'rmsprop'"):
        TrainConfig(optimizer="rmsprop")


def test_fit_check_fits_two_frames(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from edgeseg.cli.main import main as cli_main
    from tests.train_data import make_dataset

    data = make_dataset(tmp_path / "ds", frames=6)
    assert cli_main(["bench", "fit-check", "--profile", "edge", "--data", str(data), "--frames", "2",
                     "--steps", "30", "--set", "model.width_multiplier=0.0625",
                     "--set", "data.resolution=[96, 64]",
                     "--set", "train.rgb.learning_rate=0.01"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("fit_check")]
    pa = [float(line.split("train PA ")[1].split(",")[0]) for line in lines]
    assert len(pa) == 6 and pa[-1] > pa[0] and pa[-1] > 0.6

"""The CRF's own learning rate (issue 14): with the net's rate, a few Adam steps leave the CRF
at its Potts initialisation; with ``train.crf_lr_multiplier`` the same steps move it."""

from __future__ import annotations

import torch
from torch import nn

from edgeseg.config.model import CRFConfig
from edgeseg.config.train import StageConfig, TrainConfig
from edgeseg.errors import ConfigError
from edgeseg.model.crf import CRFRNN
from edgeseg.train.optim import build_optimizer, build_scheduler


class _TinyNet(nn.Module):
    """A 1x1 convolution producing unaries, then the CRF-RNN (named ``crf`` like the FCN's)."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.score = nn.Conv2d(3, 4, 1)
        self.crf = CRFRNN(num_classes=4, config=CRFConfig(theta_alpha_px=6.0, theta_gamma_px=1.0,
                                                          downsample=1, iterations_train=3))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.crf(self.score(image / 128.0 - 1.0), image)


def _crf_change(multiplier: float, steps: int = 5) -> float:
    net = _TinyNet()
    stage = StageConfig(iterations=100, learning_rate=2e-4)
    train = TrainConfig(optimizer="adam", crf_lr_multiplier=multiplier)
    optimizer = build_optimizer(net, train=train, stage=stage)
    scheduler = build_scheduler(optimizer, train=train, iterations=stage.iterations)
    before = [p.detach().clone() for p in net.crf.parameters()]
    gen = torch.Generator().manual_seed(1)
    image = torch.rand(2, 3, 20, 24, generator=gen) * 255
    labels = (image[:, 0] > 128).long() + 2 * (image[:, 1] > 128).long()
    for _ in range(steps):
        optimizer.zero_grad()
        nn.functional.cross_entropy(net(image), labels).backward()
        optimizer.step()
        scheduler.step()
    return max(float((p.detach() - b).abs().max()) for p, b in zip(net.crf.parameters(), before))


def test_crf_parameters_get_their_own_group_and_rate() -> None:
    net = _TinyNet()
    optimizer = build_optimizer(net, train=TrainConfig(optimizer="adam", crf_lr_multiplier=50.0),
                                stage=StageConfig(iterations=10, learning_rate=1e-3))
    assert len(optimizer.param_groups) == 3
    crf_group = optimizer.param_groups[2]
    assert {id(p) for p in crf_group["params"]} == {id(p) for p in net.crf.parameters()}
    assert abs(crf_group["lr"] - 5e-2) < 1e-12 and crf_group["weight_decay"] == 0.0
    assert abs(optimizer.param_groups[0]["lr"] - 1e-3) < 1e-12
    no_crf = build_optimizer(nn.Conv2d(3, 4, 1), train=TrainConfig(),
                             stage=StageConfig(iterations=10, learning_rate=1e-3))
    assert len(no_crf.param_groups) == 2


def test_crf_moves_in_a_few_steps_with_its_rate_and_not_without() -> None:
    old, new = _crf_change(1.0), _crf_change(50.0)
    # Adam moves a parameter by at most about lr per step: 5 steps at 2e-4 stay below 1e-3.
    assert old < 1.1e-3
    assert new > 0.02 and new > 20 * old


def test_bad_multiplier_is_a_config_error() -> None:
    try:
        TrainConfig(crf_lr_multiplier=-1.0)
    except ConfigError as err:
        assert "crf_lr_multiplier" in str(err)
    else:
        raise AssertionError("expected a ConfigError")


def test_eval_without_crf_takes_the_crf_off_checkpoints_only() -> None:
    import pytest

    from edgeseg.errors import InputError
    from edgeseg.evaluation.predictors import open_model
    from edgeseg.pretrained import default_model_path

    with_crf = open_model(default_model_path("checkpoint"))
    without = open_model(default_model_path("checkpoint"), without_crf=True)
    assert with_crf.net.crf is not None and without.net.crf is None
    with pytest.raises(InputError, match="--no-crf: expected a checkpoint"):
        open_model(default_model_path("onnx"), without_crf=True)

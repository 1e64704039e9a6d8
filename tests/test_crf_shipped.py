"""The CRF at the geometry the default model ships with (320x180, the kernel widths edgeseg
tune-crf chose: θα 169.6 px, θβ 7.97, θγ 0.57 px; mean field on a 1/4 grid + guided
upsampling), on real unaries: the default
FCN's scores for bundled frames, with the trained CRF parameters. Bounds on both sides: the
CRF must change labels (so agreement means something) and stay close to its references."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from edgeseg.data.reader import DatasetReader  # noqa: E402
from edgeseg.model.crf import CRFRNN  # noqa: E402
from edgeseg.preprocess.pipeline import FramePreprocessor  # noqa: E402
from edgeseg.pretrained import default_model_path  # noqa: E402
from edgeseg.runtime.crf import CRFParameters, SeparableCRF  # noqa: E402
from edgeseg.train.checkpoint import load_trained_net  # noqa: E402

DATA = Path(__file__).parent / "data" / "warehouse"
FRAMES = (0, 3)


@pytest.fixture(scope="module")
def shipped() -> dict:
    """Per frame: unary (6, H, W), network-input rgb (3, H, W), labels; the CRF config and state."""
    net, profile, _ = load_trained_net(default_model_path("checkpoint"))
    assert profile.crf.downsample == 4 and profile.crf.theta_alpha_px == pytest.approx(169.62, abs=0.01)
    assert not profile.crf.use_height  # else the height channel must be passed below
    reader = DatasetReader(DATA, split="test")
    pre = FramePreprocessor(profile.ground, profile.encoding, plane_policy="per_frame")
    frames = []
    for index in FRAMES:
        frame = reader[index]
        net_input = pre.network_input(frame)
        rgb, depth = net_input.rgb, net_input.depth
        with torch.no_grad():
            unary = net.forward_fcn(torch.from_numpy(rgb)[None], torch.from_numpy(depth)[None])
        frames.append({"unary": unary, "rgb": torch.from_numpy(rgb)[None], "labels": frame.labels})
    return {"frames": frames, "config": profile.crf, "state": net.crf.state_dict()}


def _layer(config, state) -> CRFRNN:
    layer = CRFRNN(num_classes=6, config=config).eval()
    layer.load_state_dict(state)
    return layer


def _pa(labels: np.ndarray, truth: np.ndarray) -> float:
    keep = truth != 255
    return float((labels[keep] == truth[keep]).mean())


def test_separable_bilateral_is_close_to_exact_at_the_shipped_geometry(shipped: dict) -> None:
    # Measured with the first default model (θα 27, θβ 13, θγ 1): mean |ΔQ| 0.003 / 0.005, labels
    # 99.2 % / 98.4 % equal, CRF changes 10 % / 14 %.
    cfg, state = shipped["config"], shipped["state"]
    separable, exact = _layer(cfg, state), _layer(dataclasses.replace(cfg, bilateral="exact"), state)
    for f in shipped["frames"]:
        with torch.no_grad():
            q_sep = torch.softmax(separable(f["unary"], f["rgb"]), 1)
            q_exact = torch.softmax(exact(f["unary"], f["rgb"]), 1)
        unary_labels = f["unary"].argmax(1)
        changed = (q_exact.argmax(1) != unary_labels).float().mean().item()
        deviation = (q_exact - q_sep).abs().mean().item()
        agreement = (q_exact.argmax(1) == q_sep.argmax(1)).float().mean().item()
        assert 0.05 < changed < 0.3, changed
        assert 1e-4 < deviation < 0.01, deviation  # an approximation, but a close one
        assert agreement > 0.975, agreement


def test_grid_and_guided_upsampling_match_a_full_resolution_mean_field(shipped: dict) -> None:
    # Reference: the same mean field at full resolution (downsample 1). Measured (2026-12-20
    # model): labels 99.1 % / 98.5 % equal; PA gain over the FCN alone 0.013 vs 0.013 and 0.037
    # vs 0.034; the reference changes 5.0 % / 12.7 % of the FCN's labels.
    cfg, state = shipped["config"], shipped["state"]
    runtime = SeparableCRF(cfg, CRFParameters.from_state({k: v.numpy() for k, v in state.items()},
                                                         prefix=""))
    grid_torch = _layer(cfg, state)
    reference = _layer(dataclasses.replace(cfg, downsample=1), state)
    for f in shipped["frames"]:
        unary = f["unary"][0].numpy()
        ours = runtime.refine_labels(unary, f["rgb"][0].numpy().transpose(1, 2, 0).copy())
        with torch.no_grad():
            same_path = grid_torch(f["unary"], f["rgb"])[0].argmax(0).numpy()
            full = reference(f["unary"], f["rgb"])[0].argmax(0).numpy()
        unary_labels = unary.argmax(0)
        assert (ours == same_path).mean() > 0.999  # runtime = torch layer on the same path
        assert 0.04 < (full != unary_labels).mean() < 0.3
        assert (ours == full).mean() > 0.96
        gain = _pa(ours, f["labels"]) - _pa(unary_labels, f["labels"])
        gain_reference = _pa(full, f["labels"]) - _pa(unary_labels, f["labels"])
        assert gain > 0.005 and 0.6 < gain / gain_reference < 1.4, (gain, gain_reference)

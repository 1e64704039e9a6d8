"""The CRF-RNN layer: exact kernels equal a brute-force dense mean field; the separable
approximation's deviation is measured and bounded; errors, modes and gradients."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from edgeseg.config.model import CRFConfig
from edgeseg.errors import InputError
from edgeseg.model.crf import CRFRNN, box_filter
from edgeseg.scenes.frames import draw_aisle_frame, fcn_like_unaries


def brute_force_mean_field(unary: np.ndarray, image: np.ndarray, cfg: CRFConfig,
                           w_s: np.ndarray, w_b: np.ndarray, mu: np.ndarray,
                           height: np.ndarray | None = None) -> np.ndarray:
    """Dense O(N²) mean field with row-normalised kernels: unary (C, H, W) → logits (C, H, W)."""
    c, h, w = unary.shape
    ys, xs = np.mgrid[0:h, 0:w]
    pos = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)
    d_pos = ((pos[:, None] - pos[None]) ** 2).sum(-1)
    col = image.reshape(3, -1).T.astype(np.float64)
    d_col = ((col[:, None] - col[None]) ** 2).sum(-1) / cfg.theta_beta ** 2
    if height is not None:
        hh = height.reshape(-1).astype(np.float64)
        d_col = d_col + (hh[:, None] - hh[None]) ** 2 / cfg.theta_height ** 2
    k_s = np.exp(-d_pos / (2 * cfg.theta_gamma_px ** 2))
    k_b = np.exp(-d_pos / (2 * cfg.theta_alpha_px ** 2) - d_col / 2)
    k_s /= k_s.sum(1, keepdims=True)
    k_b /= k_b.sum(1, keepdims=True)
    u = unary.reshape(c, -1).T.astype(np.float64)

    def softmax(x: np.ndarray) -> np.ndarray:
        e = np.exp(x - x.max(1, keepdims=True))
        return e / e.sum(1, keepdims=True)

    q, logits = softmax(u), u
    for _ in range(cfg.iterations_infer):
        message = (k_b @ q) * w_b + (k_s @ q) * w_s
        logits = u - message @ mu.T
        q = softmax(logits)
    return logits.T.reshape(c, h, w)


def _tiny_scene(h: int = 9, w: int = 11, c: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    image = np.zeros((3, h, w), np.float32)
    image[:, :, : w // 2] = np.array([200.0, 40.0, 40.0])[:, None, None]
    image[:, :, w // 2:] = np.array([40.0, 60.0, 210.0])[:, None, None]
    image += rng.normal(0, 6, image.shape).astype(np.float32)
    unary = rng.normal(0, 1.5, (c, h, w)).astype(np.float32)
    return unary, image


@pytest.mark.parametrize("use_height", [False, True])
def test_exact_kernels_equal_brute_force_dense_mean_field(use_height: bool) -> None:
    # θγ = 3 → taps out to 12 px cover the 9x11 image: the 1-D passes are the exact Gaussian.
    cfg = CRFConfig(bilateral="exact", downsample=1, theta_alpha_px=4.0, theta_beta=30.0,
                    iterations_infer=6, use_height=use_height, theta_height=20.0)
    unary, image = _tiny_scene()
    height = np.random.default_rng(1).uniform(0, 60, (1, 9, 11)).astype(np.float32)
    layer = CRFRNN(num_classes=3, config=cfg).eval()
    with torch.no_grad():  # learned-looking, non-Potts parameters
        layer.spatial_weight.copy_(torch.tensor([2.0, 3.0, 1.5]))
        layer.bilateral_weight.copy_(torch.tensor([4.0, 2.5, 5.0]))
        layer.compatibility.copy_(-torch.eye(3) + 0.3 * torch.tensor(
            [[0.0, 1.0, 0.5], [1.0, 0.0, -0.2], [0.5, -0.2, 0.0]]))
        ours = layer(torch.from_numpy(unary)[None], torch.from_numpy(image)[None],
                     torch.from_numpy(height)[None] if use_height else None)[0].numpy()
    expected = brute_force_mean_field(unary, image, cfg, layer.spatial_weight.detach().numpy(),
                                      layer.bilateral_weight.detach().numpy(),
                                      layer.compatibility.detach().numpy(),
                                      height[0] if use_height else None)
    np.testing.assert_allclose(ours, expected, atol=2e-4)


def test_separable_bilateral_deviation_from_exact_is_small() -> None:
    # A 48x27 warehouse frame (θ scaled with it): measured mean |ΔQ| 0.0085, labels 97.5% equal.
    rgb, labels = draw_aisle_frame(width=48, height=27, seed=3)
    unary = torch.from_numpy(fcn_like_unaries(labels, seed=3, stride=2))[None]
    image = torch.from_numpy(rgb).permute(2, 0, 1)[None].float()
    base = CRFConfig(theta_alpha_px=4.0, theta_gamma_px=0.15, downsample=1)
    q = {}
    for kind in ("exact", "separable"):
        layer = CRFRNN(num_classes=6, config=dataclasses.replace(base, bilateral=kind)).eval()
        with torch.no_grad():
            q[kind] = torch.softmax(layer(unary, image), 1)
    deviation = (q["exact"] - q["separable"]).abs()
    agreement = (q["exact"].argmax(1) == q["separable"].argmax(1)).float().mean().item()
    changed = (q["exact"].argmax(1) != unary.argmax(1)).float().mean().item()
    assert changed > 0.03  # the CRF does change labels here, so agreement is informative
    assert deviation.mean().item() < 0.02
    assert agreement > 0.95


def test_iterations_follow_mode_and_output_keeps_odd_sizes() -> None:
    cfg = CRFConfig(iterations_train=1, iterations_infer=4, downsample=4)
    layer = CRFRNN(num_classes=4, config=cfg)
    unary, image = torch.randn(2, 4, 37, 53), torch.rand(2, 3, 37, 53) * 255
    assert layer.train().iterations == 1 and layer.eval().iterations == 4
    with torch.no_grad():
        one, four = layer.train()(unary, image), layer.eval()(unary, image)
    assert one.shape == four.shape == (2, 4, 37, 53)
    assert not torch.allclose(one, four)


def test_gradients_reach_crf_parameters_and_unary() -> None:
    layer = CRFRNN(num_classes=3, config=CRFConfig(downsample=2, iterations_train=2)).train()
    unary = torch.randn(1, 3, 21, 30, requires_grad=True)
    image = torch.rand(1, 3, 21, 30) * 255
    target = torch.randint(0, 3, (1, 21, 30))
    torch.nn.functional.cross_entropy(layer(unary, image), target).backward()
    for name, param in layer.named_parameters():
        assert param.grad is not None and param.grad.abs().sum() > 0, name
    assert unary.grad.abs().sum() > 0


def test_bad_inputs_name_both_sides() -> None:
    layer = CRFRNN(num_classes=3, config=CRFConfig(use_height=True))
    unary, image = torch.randn(1, 3, 16, 20), torch.rand(1, 3, 16, 20)
    with pytest.raises(InputError, match=r"image: expected .*\(1, 3, 16, 20\).*got \(1, 3, 15, 20\)"):
        layer(unary, image[:, :, :15])
    with pytest.raises(InputError, match=r"unary: expected \(N, 3, H, W\)"):
        layer(unary[:, :2], image)
    with pytest.raises(InputError, match=r"height: crf.use_height expects .*got None"):
        layer(unary, image)
    exact = CRFRNN(num_classes=3, config=CRFConfig(bilateral="exact", downsample=1))
    with pytest.raises(InputError, match="at most 4096 grid pixels"):
        exact(torch.randn(1, 3, 70, 70), torch.rand(1, 3, 70, 70))


@pytest.mark.parametrize("grad", [False, True])  # avg_pool2d / the sliced sums of training
def test_box_filter_equals_a_windowed_mean_with_replicated_borders(grad: bool) -> None:
    x = torch.randn(1, 2, 9, 13, dtype=torch.float64)
    r = 2
    padded = np.pad(x.numpy(), ((0, 0), (0, 0), (r, r), (r, r)), mode="edge")
    expected = np.zeros_like(x.numpy())
    for i in range(9):
        for j in range(13):
            expected[..., i, j] = padded[..., i:i + 2 * r + 1, j:j + 2 * r + 1].mean(axis=(-1, -2))
    x.requires_grad_(grad)
    out = box_filter(x, r)
    torch.testing.assert_close(out.detach(), torch.from_numpy(expected), atol=1e-12, rtol=0)
    if grad:  # d(Σ out·g)/dx by hand: each output spreads g/(2r+1)² over its padded window
        g = torch.randn_like(out)
        (grad_x,) = torch.autograd.grad(out, x, g)
        spread = np.zeros_like(padded)
        for i in range(9):
            for j in range(13):
                spread[..., i:i + 2 * r + 1, j:j + 2 * r + 1] += g[..., i, j, None, None].numpy() / 25
        # replicate padding: the border rows/columns of the pad fold back onto the edge pixels
        spread[..., r, :] += spread[..., :r, :].sum(-2)
        spread[..., -r - 1, :] += spread[..., -r:, :].sum(-2)
        spread[..., :, r] += spread[..., :, :r].sum(-1)
        spread[..., :, -r - 1] += spread[..., :, -r:].sum(-1)
        torch.testing.assert_close(grad_x, torch.from_numpy(spread[..., r:-r, r:-r]), atol=1e-12,
                                   rtol=0)


@pytest.mark.parametrize("theta_gamma", [0.4, 1.3])
def test_the_spatial_gaussian_with_a_gradient_equals_the_convolutions(theta_gamma: float) -> None:
    """Training filters by banded-matrix products, inference by two convolutions: the same
    values (float64), and the products' gradient is the finite-difference one (gradcheck)."""
    crf = CRFRNN(num_classes=3, config=CRFConfig(theta_gamma_px=theta_gamma, downsample=1)).double()
    taps = crf.spatial_taps.numpy()
    assert len(taps) >= 3
    x = torch.randn(2, 3, 7, 11, dtype=torch.float64)
    by_convolution = crf._spatial(x)
    # the oracle: zero-padded 1-D filtering along each axis with numpy
    r = len(taps) // 2
    expected = np.zeros_like(x.numpy())
    padded = np.pad(x.numpy(), ((0, 0), (0, 0), (r, r), (r, r)))
    for dy in range(len(taps)):
        for dx in range(len(taps)):
            expected += taps[dy] * taps[dx] * padded[..., dy:dy + 7, dx:dx + 11]
    torch.testing.assert_close(by_convolution, torch.from_numpy(expected), atol=1e-12, rtol=0)
    x.requires_grad_(True)
    torch.testing.assert_close(crf._spatial(x).detach(), by_convolution, atol=1e-12, rtol=0)
    assert torch.autograd.gradcheck(crf._spatial, (x,))


@pytest.mark.parametrize("name, value", [("downsample", 1.5), ("downsample", True),
                                         ("guide_radius_px", 2.0), ("iterations_infer", 5.0)])
def test_crf_config_refuses_non_integer_counts(name: str, value) -> None:
    from edgeseg.errors import ConfigError

    with pytest.raises(ConfigError, match=f"crf.{name}: expected an integer, got {value!r}"):
        CRFConfig(**{name: value})
    CRFConfig(**{name: np.int64(2)})  # numpy integers (e.g. read from an array) are integers

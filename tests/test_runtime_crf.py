"""The torch-free CRF (edgeseg.runtime.crf): parity with the torch layer, the CI-sized check
against pydensecrf, and that the runtime still never imports torch."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from edgeseg.benchmarks.crf_agreement import AgreementAccumulator
from edgeseg.config.model import CRFConfig
from edgeseg.errors import ConfigError, InputError
from edgeseg.model.crf import CRFRNN
from edgeseg.runtime.crf import CRFParameters, SeparableCRF
from edgeseg.scenes.frames import synthetic_frames


def _relative(x: np.ndarray) -> np.ndarray:
    return x - x[-1:]  # logits are defined up to a per-pixel constant


@pytest.mark.parametrize("size,downsample,use_height", [((90, 160), 4, False), ((37, 53), 3, True),
                                                        ((20, 24), 1, False)])
def test_runtime_matches_torch_layer(size: tuple[int, int], downsample: int, use_height: bool) -> None:
    h, w = size
    frame = synthetic_frames(count=1, width=w, height=h, seed=7)[0]
    cfg = CRFConfig(theta_alpha_px=80 * w / 960, theta_gamma_px=max(0.3, 3 * w / 960),
                    downsample=downsample, use_height=use_height)
    layer = CRFRNN(num_classes=6, config=cfg).eval()
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():  # trained-looking parameters, not the Potts initialisation
        layer.spatial_weight.add_(torch.rand(6, generator=g))
        layer.bilateral_weight.sub_(torch.rand(6, generator=g))
        layer.compatibility.add_(0.3 * torch.randn(6, 6, generator=g))
    height = np.linspace(0, 200, h * w, dtype=np.float32).reshape(h, w)
    with torch.no_grad():
        expected = layer(torch.from_numpy(frame.unary_logits)[None],
                         torch.from_numpy(frame.rgb).permute(2, 0, 1)[None].float(),
                         torch.from_numpy(height)[None, None] if use_height else None)[0].numpy()
    state = {k: v.detach().numpy() for k, v in layer.state_dict().items()}
    runtime = SeparableCRF(cfg, CRFParameters.from_state(state, prefix=""))
    args = (frame.unary_logits, frame.rgb, height if use_height else None)
    logits = runtime.refine_logits(*args)
    np.testing.assert_allclose(_relative(logits), _relative(expected), atol=2e-3)
    labels = runtime.refine_labels(*args)
    assert labels.dtype == np.uint8 and labels.shape == (h, w)
    assert (labels == expected.argmax(0)).mean() > 0.999


def _mean_field_oracle(unary: np.ndarray, rgb: np.ndarray, cfg: CRFConfig,
                       params: CRFParameters) -> np.ndarray:
    """The documented mean field at downsample 1, pixel by pixel in float64 (loops, no
    matrices, no shortcuts): Q = softmax(unary − P); bilateral message = the horizontal then
    the vertical edge-aware pass with line weights exp(−((a − b)²/θα² + |f_a − f_b|²)/2)
    (f = rgb/θβ, weights floored at exp(−27.6)), divided by the same passes over ones; spatial
    message = the Gaussian of θγ (taps to 4θγ, zero borders) divided by that of ones;
    P_c = Σ_l μ[c, l]·(w_b,l·bilateral_l + w_s,l·spatial_l). Returns unary − P."""
    c, h, w = unary.shape
    feats = rgb.astype(np.float64) / cfg.theta_beta

    def weight(fa, fb, distance):
        arg = -0.5 * ((distance / cfg.theta_alpha_px) ** 2 + np.sum((fa - fb) ** 2))
        return np.exp(max(arg, -27.6))

    radius = max(1, int(np.ceil(4.0 * cfg.theta_gamma_px)))

    def gauss(d):
        return np.exp(-0.5 * (d / cfg.theta_gamma_px) ** 2) if abs(d) <= radius else 0.0

    def bilateral(q):
        across = np.zeros_like(q)
        for y in range(h):
            for x in range(w):
                for x2 in range(w):
                    across[..., y, x] += weight(feats[y, x], feats[y, x2], x - x2) * q[..., y, x2]
        down = np.zeros_like(q)
        for x in range(w):
            for y in range(h):
                for y2 in range(h):
                    down[..., y, x] += weight(feats[y, x], feats[y2, x], y - y2) * across[..., y2, x]
        return down

    def spatial(q):
        out = np.zeros_like(q)
        for y in range(h):
            for x in range(w):
                for y2 in range(h):
                    for x2 in range(w):
                        out[..., y, x] += gauss(y - y2) * gauss(x - x2) * q[..., y2, x2]
        return out

    ones = np.ones((1, h, w))
    norm_b, norm_s = bilateral(ones), spatial(ones)
    pairwise = np.zeros((c, h, w))
    mu = params.compatibility.astype(np.float64)
    for _ in range(cfg.iterations_infer):
        z = unary - pairwise
        q = np.exp(z - z.max(axis=0))
        q /= q.sum(axis=0)
        messages = (params.bilateral_weight[:, None, None] * bilateral(q) / norm_b
                    + params.spatial_weight[:, None, None] * spatial(q) / norm_s)
        pairwise = np.einsum("cl,lhw->chw", mu, messages)
    return unary - pairwise


@pytest.mark.parametrize("classes,scale,iterations", [(3, 1.0, 4), (4, 12.0, 3), (2, 1.0, 1)])
def test_runtime_matches_a_pixel_by_pixel_mean_field(classes: int, scale: float, iterations: int) -> None:
    """Downsample 1 (no guided upsampling): the grid mean field against the formula. scale
    12 makes the pairwise bound exceed the softmax stabiliser's limit (the per-iteration max
    path); 2 classes leave one filtered class."""
    rng = np.random.default_rng(classes)
    h, w = 6, 7
    cfg = CRFConfig(theta_alpha_px=2.5, theta_beta=40.0, theta_gamma_px=0.8, downsample=1,
                    iterations_infer=iterations)
    params = CRFParameters(spatial_weight=scale * rng.uniform(1, 3, classes).astype(np.float32),
                           bilateral_weight=scale * rng.uniform(2, 4, classes).astype(np.float32),
                           compatibility=(-np.eye(classes) + 0.2 * rng.standard_normal(
                               (classes, classes))).astype(np.float32))
    unary = (3.0 * rng.standard_normal((classes, h, w))).astype(np.float32)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    expected = _mean_field_oracle(unary.astype(np.float64), rgb, cfg, params)
    got = SeparableCRF(cfg, params).refine_logits(unary, rgb)
    np.testing.assert_allclose(_relative(got), _relative(expected), atol=2e-4 * scale)
    labels = SeparableCRF(cfg, params).refine_labels(unary, rgb)
    np.testing.assert_array_equal(labels, expected.argmax(0))


def test_runtime_rejects_non_finite_scores_anywhere() -> None:
    cfg = CRFConfig(downsample=4)
    crf = SeparableCRF(cfg, CRFParameters.initial(cfg, 3))
    rgb = np.zeros((10, 13, 3), np.uint8)
    for y, x, value in ((0, 0, np.nan), (9, 12, np.inf), (9, 1, -np.inf), (3, 12, np.nan)):
        unary = np.zeros((3, 10, 13), np.float32)  # 10 x 13: partial blocks at the bottom/right
        unary[1, y, x] = value
        with pytest.raises(InputError, match="expected finite scores, got 1 NaN/inf"):
            crf.refine_labels(unary, rgb)


def test_runtime_bad_inputs() -> None:
    cfg = CRFConfig(downsample=2, use_height=True)
    crf = SeparableCRF(cfg, CRFParameters.initial(cfg, 3))
    unary, rgb = np.zeros((3, 10, 12), np.float32), np.zeros((10, 12, 3), np.uint8)
    with pytest.raises(InputError, match=r"rgb: expected \(10, 12, 3\) to match unary"):
        crf.refine_labels(unary, rgb[:9])
    with pytest.raises(InputError, match=r"unary: expected float32 \(3, H, W\)"):
        crf.refine_labels(unary[:2], rgb)
    with pytest.raises(InputError, match=r"height: crf.use_height expects \(10, 12\)"):
        crf.refine_labels(unary, rgb)
    with pytest.raises(ConfigError, match="runtime implements 'separable'"):
        SeparableCRF(CRFConfig(bilateral="exact"), CRFParameters.initial(cfg, 3))


@pytest.mark.parametrize("iterations,agrees", [(10, True), (1, False)])
def test_agreement_with_pydensecrf_on_small_frames(iterations: int, agrees: bool) -> None:
    """CI-sized version of the benchmark: 3 frames at 320x180 (θ scaled by 1/3), grid 1/4,
    pydensecrf with 10 iterations, ours with ``iterations``.

    Measured (ours with 10 / 2 / 1 iterations): changed-pixel agreement 0.911 / 0.901 / 0.855,
    worst frame 0.897 / 0.877 / 0.829, mIU gain recovered 0.99 / 1.17 / 1.72, trimap-band gain
    0.90 / 1.01 / 1.42: too few iterations overshoot, so the bounds hold on both sides. The
    full-size figures come from ``python -m edgeseg.benchmarks.crf``.
    """
    pytest.importorskip("pydensecrf")
    from edgeseg.benchmarks.crf import pydensecrf_labels

    scale = 320 / 960
    reference_cfg = CRFConfig(theta_alpha_px=80 * scale, theta_gamma_px=3 * scale, downsample=4)
    cfg = CRFConfig(theta_alpha_px=80 * scale, theta_gamma_px=3 * scale, downsample=4,
                    iterations_infer=iterations)
    ours = SeparableCRF(cfg, CRFParameters.initial(cfg, 6))
    acc = AgreementAccumulator(6, band_px=20 * scale)
    for frame in synthetic_frames(count=3, width=320, height=180, seed=50):
        reference = pydensecrf_labels(frame.rgb, frame.unary_logits, reference_cfg, 10)[0]
        acc.add(ours=ours.refine_labels(frame.unary_logits, frame.rgb), reference=reference,
                unary=frame.unary_logits.argmax(0).astype(np.uint8), truth=frame.labels)
    summary = acc.summary()
    assert summary["changed_pixels"] > 1000
    assert summary["miou_reference"] > summary["miou_unary"] + 0.01
    within = (summary["changed_pixel_agreement"] >= 0.89
              and summary["changed_pixel_agreement_min_frame"] >= 0.88
              and 0.85 <= summary["miou_gain_recovered"] <= 1.15
              and 0.8 <= summary["band_gain_recovered"] <= 1.15)
    assert within == agrees, summary


def test_runtime_crf_does_not_import_torch() -> None:
    code = ("import sys, edgeseg.runtime, edgeseg.runtime.crf; "
            "bad = [m for m in ('torch', 'open3d', 'onnx') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)

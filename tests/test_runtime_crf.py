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
from edgeseg.runtime.crf import (
    CRFParameters,
    SeparableCRF,
    _block_mean,
    _gaussian_taps,
    _line_kernels,
    _matmul_small,
    _planes_block_mean,
    _spatial_is_identity,
    _zero_border_sums,
)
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


@pytest.mark.parametrize("classes,scale,iterations,theta_gamma", [(3, 1.0, 4, 0.8), (4, 12.0, 3, 0.8),
                                                                (2, 1.0, 1, 0.8), (3, 1.0, 4, 0.15)])
def test_runtime_matches_a_pixel_by_pixel_mean_field(classes: int, scale: float, iterations: int,
                                                     theta_gamma: float) -> None:
    """Downsample 1 (no guided upsampling): the grid mean field against the formula. scale
    12 makes the pairwise bound exceed the softmax stabiliser's limit (the per-iteration max
    path); 2 classes leave one filtered class; θγ 0.15 is a spatial Gaussian the runtime skips
    (``_spatial_is_identity``), which the oracle still computes tap by tap."""
    rng = np.random.default_rng(classes)
    h, w = 6, 7
    cfg = CRFConfig(theta_alpha_px=2.5, theta_beta=40.0, theta_gamma_px=theta_gamma, downsample=1,
                    iterations_infer=iterations)
    params = CRFParameters(spatial_weight=scale * rng.uniform(1, 3, classes).astype(np.float32),
                           bilateral_weight=scale * rng.uniform(2, 4, classes).astype(np.float32),
                           compatibility=(-np.eye(classes) + 0.2 * rng.standard_normal(
                               (classes, classes))).astype(np.float32))
    unary = (3.0 * rng.standard_normal((classes, h, w))).astype(np.float32)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    expected = _mean_field_oracle(unary.astype(np.float64), rgb, cfg, params)
    runtime = SeparableCRF(cfg, params)
    assert runtime._spatial_identity is (theta_gamma < 0.1666)  # the case takes the path it names
    got = runtime.refine_logits(unary, rgb)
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


def test_gaussian_taps_by_hand() -> None:
    """Taps exp(−d²/2σ²) for d in [−r, r], r = max(1, ⌈4σ⌉): σ 0.5 → r 2 by hand; σ 0.2 →
    ⌈0.8⌉ = 1; σ 2 → 17 taps."""
    e = np.exp
    np.testing.assert_allclose(_gaussian_taps(0.5), [e(-8.0), e(-2.0), 1.0, e(-2.0), e(-8.0)], rtol=1e-6)
    np.testing.assert_allclose(_gaussian_taps(0.2), [e(-12.5), 1.0, e(-12.5)], rtol=1e-5)
    d = np.arange(-8, 9)
    np.testing.assert_allclose(_gaussian_taps(2.0), e(-d * d / 8.0), rtol=1e-6)
    assert _gaussian_taps(2.0).dtype == np.float32


@pytest.mark.parametrize("sigma,identity", [(0.1, True), (0.165, True), (0.168, False), (0.3, False),
                                            (1.0, False)])
def test_spatial_filter_is_skipped_only_below_float32_resolution(sigma: float, identity: bool) -> None:
    """Below σ = 0.25 the taps are (e, 1, e) with e = exp(−1/(2σ²)); the 2-D kernel's
    off-centre weight is (1 + 2e)² − 1 = 4e + 4e² (relative to the centre), under 2^-24 when
    e < 2^-26 = 1.49e-8, i.e. σ < 1/sqrt(2·ln(2^26)) = 0.1666 (by hand)."""
    assert _spatial_is_identity(_gaussian_taps(sigma)) is identity


@pytest.mark.parametrize("sigma", [0.5, 2.0])
def test_zero_border_sums_equal_scipy_on_a_line_of_ones(sigma: float) -> None:
    """The spatial normaliser: the centred 1-D filter of ones with zero borders, as
    scipy.ndimage.correlate1d(mode='constant') computes it, lines shorter and longer than the taps."""
    from scipy import ndimage

    taps = _gaussian_taps(sigma)
    for length in (1, 4, 11, 30):
        expected = ndimage.correlate1d(np.ones(length), taps.astype(np.float64), mode="constant", cval=0.0)
        got = _zero_border_sums(length, taps)
        assert got.shape == (length,)
        np.testing.assert_allclose(got, expected, rtol=1e-12)


def _block_mean_oracle(plane: np.ndarray, f: int) -> np.ndarray:
    """float64 means of the f x f blocks, partial blocks at the bottom/right over their pixels."""
    h, w = plane.shape[:2]
    out = np.zeros((-(-h // f), -(-w // f)) + plane.shape[2:])
    for by in range(out.shape[0]):
        for bx in range(out.shape[1]):
            out[by, bx] = plane[by * f:(by + 1) * f, bx * f:(bx + 1) * f].astype(np.float64).mean(axis=(0, 1))
    return out


def test_block_mean_by_hand_and_against_the_oracle() -> None:
    plane = np.arange(16, dtype=np.float32).reshape(4, 4)
    np.testing.assert_array_equal(_block_mean(plane, 2), [[2.5, 4.5], [10.5, 12.5]])
    np.testing.assert_array_equal(_block_mean(plane, 4), [[7.5]])
    np.testing.assert_array_equal(_block_mean(plane, 3), [[5.0, 7.0], [13.0, 15.0]])  # 4 = 3 + 1
    rng = np.random.default_rng(5)
    for shape, f in (((10, 13), 4), ((16, 24), 8), ((9, 12, 3), 3), ((12, 18, 3), 2), ((7, 5), 8),
                     ((3, 17), 4), ((17, 3, 3), 4), ((11, 11, 3), 4), ((6, 9), 1)):
        plane = rng.uniform(0, 255, shape).astype(np.float32)
        got = _block_mean(plane, f)
        assert got.dtype == np.float32
        np.testing.assert_allclose(got, _block_mean_oracle(plane, f), rtol=1e-5, err_msg=f"{shape} {f}")
    for shape, f in (((3, 12, 10), 4), ((2, 10, 13), 4), ((4, 9, 9), 3), ((2, 5, 7), 1)):
        planes = rng.uniform(-5, 5, shape).astype(np.float32)
        expected = np.stack([_block_mean_oracle(p, f) for p in planes])
        np.testing.assert_allclose(_planes_block_mean(planes, f), expected, rtol=1e-5, atol=1e-6,
                                   err_msg=f"{shape} {f}")


def test_line_kernels_match_the_formula() -> None:
    """exp(−((a − b)²/σ² + |f_a − f_b|²)/2) per line, float64 by loops, floored at exp(−27.6):
    the last line has a feature 20 units off, whose weights are the floor."""
    rng = np.random.default_rng(2)
    feats = rng.uniform(0, 2, (3, 5, 3)).astype(np.float32)
    feats[2, 4] += 20.0
    sigma = 1.7
    expected = np.empty((3, 5, 5))
    for m in range(3):
        for a in range(5):
            for b in range(5):
                colour = np.sum((feats[m, a].astype(np.float64) - feats[m, b]) ** 2)
                arg = -0.5 * ((a - b) ** 2 / sigma**2 + colour)
                expected[m, a, b] = np.exp(max(arg, -27.6))
    assert expected[2, 4, :4].max() == pytest.approx(np.exp(-27.6))
    np.testing.assert_allclose(_line_kernels(feats, sigma), expected, rtol=2e-4)


def test_too_few_classes_and_mismatched_parameters_are_refused() -> None:
    cfg = CRFConfig(downsample=2)
    with pytest.raises(InputError, match="expected at least 2 classes, got 1"):
        SeparableCRF(cfg, CRFParameters.initial(cfg, 1))
    with pytest.raises(InputError, match=r"expected weights \(3,\) and compatibility \(3, 3\)"):
        CRFParameters(np.ones(3, np.float32), np.ones(3, np.float32), np.ones((3, 2), np.float32))
    with pytest.raises(InputError, match=r"expected weights \(3,\)"):
        CRFParameters(np.ones(3, np.float32), np.ones(2, np.float32), np.ones((3, 3), np.float32))
    with pytest.raises(InputError, match=r"expected keys \['crf.compatibility'\]"):
        CRFParameters.from_state({"crf.spatial_weight": np.ones(2), "crf.bilateral_weight": np.ones(2)})


def test_matmul_in_column_blocks_equals_the_float64_product() -> None:
    """The mix at a grid larger than one BLAS call takes (6 classes: 3333 columns a call):
    7000 columns in three blocks, the last partial, against numpy's float64 product."""
    rng = np.random.default_rng(4)
    a = rng.standard_normal((6, 10)).astype(np.float32)
    b = rng.standard_normal((10, 7000)).astype(np.float32)
    out = np.full((6, 7000), np.nan, np.float32)
    assert _matmul_small(a, b, out) is out
    np.testing.assert_allclose(out, a.astype(np.float64) @ b, rtol=1e-5, atol=1e-5)

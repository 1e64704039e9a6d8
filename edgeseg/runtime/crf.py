"""The CRF-RNN of ``edgeseg.model.crf`` in numpy/OpenCV, for the torch-free runtime.

Same algorithm, same parameters (``CRFConfig`` + learned weights and compatibility): mean field
on a grid ``downsample`` times coarser with the spatial Gaussian as two 1-D passes and the
bilateral kernel as a horizontal then a vertical edge-aware pass (batched small matrices),
each normalised to a weighted average; then the last iteration's pairwise term is brought to
full resolution by a colour-guided filter and added to the full-resolution unary. A parity
test holds it to the torch layer. Only ``bilateral: separable`` is implemented here (the
exact O(N²) kernel is a test oracle, not a runtime path).

Why it is fast (measurements: ``edgeseg bench crf``, docs/results.md): on the grid the
state is laid out (rows, classes, columns), so each bilateral pass is one batched matmul of
all classes (Q^T·K, the kernels are symmetric) and the spatial Gaussian two OpenCV 1-D passes
over all classes; each line kernel is one matmul of augmented features (position terms
included) and one exp; the kernel weights, normalisers and the compatibility transform are
folded into one (C, 2C) matrix applied once per iteration. At full resolution the pairwise
term is computed relative to the last class (softmax and argmax do not change when a
per-pixel constant is added to every class), which saves one class of guided-filter planes;
each class's four coefficient planes are resized as one 4-channel image and applied by one
multiply and one channel sum, and labels come from a running compare instead of ``np.argmax``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from edgeseg.config.model import CRFConfig
from edgeseg.errors import ConfigError, InputError, describe_array


@dataclass(frozen=True)
class CRFParameters:
    """Learned CRF parameters: per-class kernel weights (C,) and compatibility μ (C, C)."""

    spatial_weight: np.ndarray
    bilateral_weight: np.ndarray
    compatibility: np.ndarray

    def __post_init__(self) -> None:
        c = len(self.spatial_weight)
        if self.bilateral_weight.shape != (c,) or self.compatibility.shape != (c, c):
            raise InputError(f"CRF parameters: expected weights ({c},) and compatibility ({c}, {c}), "
                             f"got {self.bilateral_weight.shape} and {self.compatibility.shape}")

    @property
    def num_classes(self) -> int:
        return len(self.spatial_weight)

    @classmethod
    def initial(cls, config: CRFConfig, num_classes: int) -> CRFParameters:
        """The untrained values: weights from the config (3 and 4), Potts compatibility −I."""
        return cls(np.full(num_classes, config.spatial_weight_init, np.float32),
                   np.full(num_classes, config.bilateral_weight_init, np.float32),
                   -np.eye(num_classes, dtype=np.float32))

    @classmethod
    def from_state(cls, state: Mapping[str, np.ndarray], prefix: str = "crf.") -> CRFParameters:
        """From a state dict as numpy arrays (``crf.spatial_weight`` etc. of SegmentationNet)."""
        names = ("spatial_weight", "bilateral_weight", "compatibility")
        missing = [prefix + n for n in names if prefix + n not in state]
        if missing:
            raise InputError(f"CRF parameters: expected keys {missing}, got {sorted(state)[:8]} …")
        return cls(*(np.asarray(state[prefix + n], np.float32) for n in names))


_LOG_TINY = np.float32(-27.6)  # log(1e-12)


def _gaussian_taps(sigma_px: float) -> np.ndarray:
    radius = max(1, math.ceil(4.0 * sigma_px))
    d = np.arange(-radius, radius + 1, dtype=np.float32)
    return np.exp(-0.5 * (d / np.float32(sigma_px)) ** 2).astype(np.float32)


def _block_mean(plane: np.ndarray, f: int) -> np.ndarray:
    """(H, W[, K]) float32 → (ceil(H/f), ceil(W/f)[, K]) means of f x f blocks (partial blocks:
    mean of their valid pixels), like ``avg_pool2d(ceil_mode=True, count_include_pad=False)``."""
    h, w = plane.shape[:2]
    hc, wc = h // f, w // f
    if f == 1:
        return np.ascontiguousarray(plane, np.float32)
    out = np.empty((-(-h // f), -(-w // f)) + plane.shape[2:], np.float32)
    if hc and wc:
        core = cv2.resize(plane[:hc * f, :wc * f], (wc, hc), interpolation=cv2.INTER_AREA)
        out[:hc, :wc] = core.reshape(out[:hc, :wc].shape)
    rest = plane.shape[2:]
    if h % f and wc:  # bottom partial row of blocks
        tail = plane[hc * f:, :wc * f].reshape((h - hc * f, wc, f) + rest)
        out[hc, :wc] = tail.mean(axis=(0, 2))
    if w % f and hc:  # right partial column of blocks
        tail = plane[:hc * f, wc * f:].reshape((hc, f, w - wc * f) + rest)
        out[:hc, wc] = tail.mean(axis=(1, 2))
    if h % f and w % f:
        out[hc, wc] = plane[hc * f:, wc * f:].mean(axis=(0, 1))
    return out


def _line_kernels(features: np.ndarray, sigma_px: float) -> np.ndarray:
    """features (M, L, K) divided by θ → (M, L, L) = exp(-((a−b)²/σ² + |f_a − f_b|²)/2),
    symmetric in (a, b)."""
    m, length, k = features.shape
    pos = np.arange(length, dtype=np.float32) / np.float32(sigma_px)
    # The exponent is bilinear in augmented features: with p = position/σ and
    # s = (|f|² + p²)/2, arg(a, b) = f_a·f_b + p_a·p_b − s_a − s_b = [f_a, p_a, −s_a, 1] ·
    # [f_b, p_b, 1, −s_b]: one matmul gives the whole argument, no (M, L, L) temporaries.
    left = np.empty((m, length, k + 3), np.float32)
    left[..., :k] = features
    left[..., k] = pos
    half_sq = 0.5 * (np.einsum("mlk,mlk->ml", features, features) + pos * pos)
    right = left.copy()
    left[..., k + 1] = -half_sq
    left[..., k + 2] = 1.0
    right[..., k + 1] = 1.0
    right[..., k + 2] = -half_sq
    arg = np.matmul(left, right.transpose(0, 2, 1))
    flat = arg.reshape(-1, length)
    # Weights below 1e-12 of the centre one become 0. Subnormal float32 values (exp of very
    # negative arguments, and their products with small Q) are 10-100x slower on x86: clamping
    # first made exp() 80x faster and the matmuls 5x (measured).
    cv2.max(flat, float(_LOG_TINY), dst=flat)
    cv2.exp(flat, flat)
    cv2.threshold(flat, 1.0001e-12, 0.0, cv2.THRESH_TOZERO, dst=flat)
    return arg


def _box(x: np.ndarray, radius: int) -> np.ndarray:
    return cv2.boxFilter(x, -1, (2 * radius + 1, 2 * radius + 1), borderType=cv2.BORDER_REPLICATE)


class SeparableCRF:
    """refine_labels / refine_logits for one frame; parameters fixed at construction.

    unary: (C, H, W) float32 FCN scores. rgb: (H, W, 3) uint8 (or float32 in 8-bit units).
    height: (H, W) float32/uint8 encoded height, required iff ``config.use_height``.
    """

    def __init__(self, config: CRFConfig, parameters: CRFParameters) -> None:
        if config.bilateral != "separable":
            raise ConfigError(f"crf.bilateral: the runtime implements 'separable', got "
                              f"{config.bilateral!r}")
        self.config = config
        self.params = parameters
        self._taps = _gaussian_taps(config.grid_theta_gamma)
        self._one_tap = np.ones(1, np.float32)
        c = parameters.num_classes
        # pairwise = [B(Q)/B(1), S(Q)/S(1)] · M: per-class kernel weights and the
        # compatibility μ (pairwise_c = Σ_l μ[c, l]·w_l·message_l) as one (C, 2C) matrix.
        compat = parameters.compatibility.astype(np.float64)
        self._mix = np.concatenate([compat * parameters.bilateral_weight.astype(np.float64),
                                    compat * parameters.spatial_weight.astype(np.float64)],
                                   axis=1).astype(np.float32)
        # Softmax stabiliser: messages are averages (≤ 1), so |pairwise| ≤ bound and the
        # unary's per-pixel maximum keeps exp() in range without a max() every iteration.
        self._bound = float(np.max(np.abs(compat) @ (np.abs(parameters.spatial_weight)
                                                     + np.abs(parameters.bilateral_weight))))
        self._num_classes = c

    def _check(self, unary: np.ndarray, rgb: np.ndarray, height: np.ndarray | None) -> None:
        c = self.params.num_classes
        if not isinstance(unary, np.ndarray) or unary.ndim != 3 or unary.shape[0] != c:
            raise InputError(f"unary: expected float32 ({c}, H, W) scores, got {describe_array(unary)}")
        if not np.isfinite(unary).all():  # NaN would argmax to class 0 everywhere, silently
            bad = int(np.count_nonzero(~np.isfinite(unary)))
            raise InputError(f"unary: expected finite scores, got {bad} NaN/inf values")
        h, w = unary.shape[1:]
        if not isinstance(rgb, np.ndarray) or rgb.shape != (h, w, 3):
            raise InputError(f"rgb: expected ({h}, {w}, 3) to match unary {unary.shape}, got "
                             f"{describe_array(rgb)}")
        if self.config.use_height and (not isinstance(height, np.ndarray) or height.shape != (h, w)):
            raise InputError(f"height: crf.use_height expects ({h}, {w}) to match unary "
                             f"{unary.shape}, got {describe_array(height)}")

    def _spatial(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The spatial Gaussian (zero borders) of x (h, K, w) into ``out`` (h, K, w): a
        horizontal pass over the (h·K, w) lines, then a vertical one over (h, K·w)."""
        h, k, w = x.shape
        horizontal = cv2.sepFilter2D(x.reshape(h * k, w), -1, self._taps, self._one_tap,
                                     borderType=cv2.BORDER_CONSTANT)
        cv2.sepFilter2D(horizontal.reshape(h, k * w), -1, self._one_tap, self._taps,
                        dst=out.reshape(h, k * w), borderType=cv2.BORDER_CONSTANT)
        return out

    def _grid_pairwise(self, unary_g: np.ndarray, feats: np.ndarray) -> np.ndarray:
        """Mean field on the grid. unary_g: (h, C, w) rows x classes x columns; feats (h, w, K).
        Returns the last iteration's pairwise term (h, C, w)."""
        cfg = self.config
        h, c, w = unary_g.shape
        sigma = cfg.grid_theta_alpha
        rows = _line_kernels(feats, sigma)  # (h, w, w), symmetric
        cols = _line_kernels(np.ascontiguousarray(feats.transpose(1, 0, 2)), sigma)  # (w, h, h)

        def bilateral(q: np.ndarray, scale: np.ndarray | None, out: np.ndarray) -> np.ndarray:
            # Q^T·K per row (K symmetric), then per column in the (w, K, h) layout; the way
            # back to (h, K, w) is fused with the normalisation.
            across = np.ascontiguousarray(np.matmul(q, rows).transpose(2, 1, 0))
            down = np.matmul(across, cols).transpose(2, 1, 0)
            if scale is None:
                out[...] = down
                return out
            return np.multiply(down, scale, out=out)

        ones = np.ones((h, 1, w), np.float32)
        inv_b = 1.0 / bilateral(ones, None, np.empty_like(ones))
        inv_s = 1.0 / self._spatial(ones, np.empty_like(ones))
        # unary − shift once; each iteration's logits − shift are then one subtraction.
        stable = self._bound < 40.0
        base = unary_g - unary_g.max(axis=1, keepdims=True) if stable else unary_g
        q = np.empty_like(unary_g)
        q_2d = q.reshape(h, c * w)  # OpenCV reads a 3-D array's last axis as channels (<= 128)
        messages = np.empty((h, 2 * c, w), np.float32)  # [bilateral | spatial] per class
        pairwise = np.zeros_like(unary_g)
        for _ in range(cfg.iterations_infer):
            np.subtract(base, pairwise, out=q)
            if not stable:
                q -= q.max(axis=1, keepdims=True)
            np.maximum(q, _LOG_TINY, out=q)  # Q ≥ ~1e-12: no subnormals in the filters
            cv2.exp(q_2d, q_2d)
            q /= q.sum(axis=1, keepdims=True)
            bilateral(q, inv_b, messages[:, :c])
            np.multiply(self._spatial(q, messages[:, c:]), inv_s, out=messages[:, c:])
            pairwise = np.matmul(self._mix, messages)
        return pairwise

    def _prepare(self, unary: np.ndarray, rgb: np.ndarray, height: np.ndarray | None):
        self._check(unary, rgb, height)
        cfg = self.config
        f = cfg.downsample
        unary = np.asarray(unary, np.float32)
        rgb_f = rgb.astype(np.float32)
        unary_g = np.stack([_block_mean(p, f) for p in unary], axis=1)  # (h, C, w)
        rgb_g = _block_mean(rgb_f, f)
        feats = rgb_g / np.float32(cfg.theta_beta)
        if cfg.use_height:
            height_g = _block_mean(np.asarray(height, np.float32), f)
            feats = np.concatenate([feats, (height_g / np.float32(cfg.theta_height))[..., None]], -1)
        pairwise = self._grid_pairwise(unary_g, np.ascontiguousarray(feats, np.float32))
        return unary, rgb_g, pairwise

    def _full_resolution(self, unary: np.ndarray, rgb: np.ndarray, rgb_g: np.ndarray,
                         pairwise: np.ndarray, want_logits: bool):
        """Guided upsampling of −pairwise relative to the last class, + unary, → labels (+logits).

        pairwise: (h, C, w) from ``_grid_pairwise``."""
        cfg = self.config
        c = unary.shape[0]
        full_h, full_w = unary.shape[1:]
        # (h, w, C−1): −(P_c − P_last), channel-last for the multi-channel box filters
        p = np.ascontiguousarray((pairwise[:, -1:] - pairwise[:, :-1]).transpose(0, 2, 1))
        guide = rgb_g * np.float32(1.0 / 255.0)
        r, eps = cfg.guide_radius_px, np.float32(cfg.guide_eps)
        mean_i = _box(guide, r)
        pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
        prods = np.stack([guide[..., i] * guide[..., j] for i, j in pairs], -1)
        cov = _box(prods, r) - np.stack([mean_i[..., i] * mean_i[..., j] for i, j in pairs], -1)
        s11, s12, s13, s22, s23, s33 = (cov[..., k] for k in range(6))
        s11, s22, s33 = s11 + eps, s22 + eps, s33 + eps
        c11, c12, c13 = s22 * s33 - s23 * s23, s13 * s23 - s12 * s33, s12 * s23 - s13 * s22
        c22, c23, c33 = s11 * s33 - s13 * s13, s12 * s13 - s11 * s23, s11 * s22 - s12 * s12
        inv_det = 1.0 / (s11 * c11 + s12 * c12 + s13 * c13)
        inv = ((c11, c12, c13), (c12, c22, c23), (c13, c23, c33))
        h, w, k = p.shape
        mean_p = _box(p, r)
        ip = _box((guide[..., :, None] * p[..., None, :]).reshape(h, w, 3 * k), r)
        cov_ip = ip.reshape(h, w, 3, k) - mean_i[..., :, None] * mean_p[..., None, :]
        # coefficient planes per class: (a_r, a_g, a_b, b), each box-averaged
        coef = np.empty((h, w, k, 4), np.float32)
        for i in range(3):
            coef[..., i] = sum((inv[i][j] * inv_det)[..., None] * cov_ip[..., j, :] for j in range(3))
        coef[..., 3] = mean_p - sum(coef[..., i] * mean_i[..., i:i + 1] for i in range(3))
        coef = _box(coef.reshape(h, w, 4 * k), r).reshape(h, w, k, 4)
        f = cfg.downsample
        planes = np.ascontiguousarray(coef.transpose(2, 3, 0, 1))  # (C−1, 4, h, w)
        rgb_planes = cv2.split(np.ascontiguousarray(rgb))
        guide_full = [np.multiply(g, np.float32(1.0 / 255.0), dtype=np.float32) for g in rgb_planes]
        logits = np.empty_like(unary) if want_logits else None
        if want_logits:
            logits[c - 1] = unary[c - 1]
        best = unary[c - 1].copy()
        labels = np.full((full_h, full_w), c - 1, np.uint8)
        fill = np.empty((full_h, full_w), np.uint8)
        term = np.empty((full_h, full_w), np.float32)
        up = np.empty((h * f, w * f), np.float32)
        for cls in range(c - 2, -1, -1):  # descending, so ties go to the lower index
            # score = a_r·R + a_g·G + a_b·B + b + unary, the coefficients bilinear from the grid
            # (single-plane resizes + multiply/add beat a 4-channel resize + channel sum 2x).
            score = np.empty((full_h, full_w), np.float32)
            cv2.resize(planes[cls, 3], (w * f, h * f), dst=up, interpolation=cv2.INTER_LINEAR)
            cv2.add(up[:full_h, :full_w], unary[cls], dst=score)
            for i in range(3):
                cv2.resize(planes[cls, i], (w * f, h * f), dst=up, interpolation=cv2.INTER_LINEAR)
                cv2.add(score, cv2.multiply(up[:full_h, :full_w], guide_full[i], dst=term),
                        dst=score)
            if want_logits:
                logits[cls] = score
            # OpenCV element-wise calls: copyTo beats np.putmask by 10x here (measured at
            # 960x540). ``>=``: ties go to the lower class index, as np.argmax's do.
            wins = cv2.compare(score, best, cv2.CMP_GE)
            cv2.max(best, score, dst=best)
            fill[:] = cls
            cv2.copyTo(fill, wins, labels)
        return labels, logits

    def refine_labels(self, unary: np.ndarray, rgb: np.ndarray,
                      height: np.ndarray | None = None) -> np.ndarray:
        """Labels uint8 (H, W): argmax of the refined scores."""
        if self.config.downsample == 1:
            return self.refine_logits(unary, rgb, height).argmax(0).astype(np.uint8)
        unary, rgb_g, pairwise = self._prepare(unary, rgb, height)
        return self._full_resolution(unary, rgb, rgb_g, pairwise, want_logits=False)[0]

    def refine_logits(self, unary: np.ndarray, rgb: np.ndarray,
                      height: np.ndarray | None = None) -> np.ndarray:
        """Refined scores float32 (C, H, W), equal to the torch layer's up to a per-pixel
        constant added to every class (softmax and argmax are unchanged by it)."""
        unary, rgb_g, pairwise = self._prepare(unary, rgb, height)
        if self.config.downsample == 1:
            return unary - pairwise.transpose(1, 0, 2)
        return self._full_resolution(unary, rgb, rgb_g, pairwise, want_logits=True)[1]

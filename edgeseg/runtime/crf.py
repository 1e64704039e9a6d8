"""The CRF-RNN of ``edgeseg.model.crf`` in numpy/OpenCV, for the torch-free runtime.

Same algorithm, same parameters (``CRFConfig`` + learned weights and compatibility): mean field
on a grid ``downsample`` times coarser with the spatial Gaussian as two 1-D passes and the
bilateral kernel as a horizontal then a vertical edge-aware pass (batched small matrices),
each normalised to a weighted average; then the last iteration's pairwise term is brought to
full resolution by a colour-guided filter and added to the full-resolution unary. A parity
test holds it to the torch layer. Only ``bilateral: separable`` is implemented here (the
exact O(N²) kernel is a test oracle, not a runtime path).

Why it is fast (measurements: ``edgeseg bench crf``, docs/results.md, docs/runtime.md): the
grid state is planar (classes, rows, columns) in float32 buffers allocated once per frame. Both
filters are normalised averages, so the last class's message is 1 − Σ of the others': C−1
classes are filtered and the last column of the (C, 2(C−1)) matrix that folds kernel weights
and the compatibility becomes a constant folded into the unary. Each bilateral pass is one
batched matmul of all filtered classes (Q·K per row, then per column), with the normaliser B(1)
folded into the column kernels; each line kernel is one matmul of augmented features and one
exp. The spatial Gaussian of every class is one OpenCV call over the planes stacked with zero
rows between them, and no call at all when it is too narrow to move a float32 message (a tuned
θγ under 1/6 of a grid cell: ``_spatial_is_identity``). The one large product (the mix) goes in
column blocks, so that at the bundled model's grid (80x45) no BLAS call starts OpenBLAS
threads, which wait on each other when the cores are shared (20x slower, measured). At full
resolution the pairwise term is computed relative to the last class (softmax and argmax do not
change when a per-pixel constant is added to every class); the guided filter's statistics are
planes of one tall image for one box filter call, its 3x3 algebra stacked-plane operations; per
class the four coefficient planes are resized singly and applied by ``accumulateProduct``, and
labels come from a running compare.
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


_LOG_TINY = np.float32(-27.6)  # log(~1e-12): the floor of Q and of the kernel weights


def _gaussian_taps(sigma_px: float) -> np.ndarray:
    radius = max(1, math.ceil(4.0 * sigma_px))
    d = np.arange(-radius, radius + 1, dtype=np.float32)
    return np.exp(-0.5 * (d / np.float32(sigma_px)) ** 2).astype(np.float32)


def _spatial_is_identity(taps: np.ndarray) -> bool:
    """True when the normalised spatial Gaussian of ``taps`` moves no message by 2^-24 or more.

    The 2-D kernel is the outer product of ``taps``; relative to its centre its other weights
    sum to o = (Σ taps / centre)² − 1. A normalised average of Q ∈ [0, 1] then differs from
    the centre value by at most o (absolute), under float32's resolution of the logits the
    messages feed when o < 2^-24 (θγ below 0.1666 grid cells)."""
    radius = len(taps) // 2
    ratio = float(taps.sum(dtype=np.float64)) / float(taps[radius])
    return ratio * ratio - 1.0 < 2.0**-24


def _zero_border_sums(length: int, taps: np.ndarray) -> np.ndarray:
    """(length,) float64: the 1-D filter ``taps`` (centred, zero borders) of a line of ones."""
    radius = len(taps) // 2
    return np.convolve(np.ones(length), taps.astype(np.float64), "full")[radius:radius + length]


# OpenBLAS runs a GEMM on several threads above m·n·k = 4·65536; on cores shared with the
# engine (and anything else) those threads wait on each other: measured 20x slower under load.
_SINGLE_THREAD_MNK = 200_000


def _matmul_small(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out = a @ b (2-D float32), in column blocks small enough for one BLAS thread."""
    m, n = a.shape
    cols = b.shape[1]
    step = max(1, _SINGLE_THREAD_MNK // max(1, m * n))
    if step >= cols:
        return np.matmul(a, b, out=out)
    for start in range(0, cols, step):
        np.matmul(a, b[:, start:start + step], out=out[:, start:start + step])
    return out


def _area_downscale(image: np.ndarray, f: int) -> np.ndarray:
    """Means of f x f blocks of an image whose sides are multiples of f. On one channel a
    power of two goes by halvings: OpenCV's 2x area path is vectorised, 2-3x faster than one
    4x step (measured; with 3 channels it is slower)."""
    while image.ndim == 2 and f % 2 == 0:
        image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2),
                           interpolation=cv2.INTER_AREA)
        f //= 2
    if f == 1:
        return image
    return cv2.resize(image, (image.shape[1] // f, image.shape[0] // f), interpolation=cv2.INTER_AREA)


def _block_mean(plane: np.ndarray, f: int) -> np.ndarray:
    """(H, W[, K]) float32 → (ceil(H/f), ceil(W/f)[, K]) means of f x f blocks (partial blocks:
    mean of their valid pixels), like ``avg_pool2d(ceil_mode=True, count_include_pad=False)``."""
    h, w = plane.shape[:2]
    hc, wc = h // f, w // f
    if f == 1:
        return np.ascontiguousarray(plane, np.float32)
    out = np.empty((-(-h // f), -(-w // f)) + plane.shape[2:], np.float32)
    if hc and wc:
        core = _area_downscale(plane[:hc * f, :wc * f], f)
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


def _planes_block_mean(planes: np.ndarray, f: int) -> np.ndarray:
    """(C, H, W) float32 → (C, ceil(H/f), ceil(W/f)) block means (``_block_mean`` per plane).
    Where f divides H no block straddles two planes, so all planes are one (C·H, W) image."""
    c, h, w = planes.shape
    if f == 1:
        return np.ascontiguousarray(planes, np.float32)
    if h % f == 0:
        return _block_mean(planes.reshape(c * h, w), f).reshape(c, h // f, -1)
    return np.stack([_block_mean(p, f) for p in planes])


def _line_kernels(features: np.ndarray, sigma_px: float) -> np.ndarray:
    """features (M, L, K) divided by θ → (M, L, L) = exp(-((a−b)²/σ² + |f_a − f_b|²)/2),
    symmetric in (a, b), floored at exp(−27.6) ≈ 1e-12."""
    m, length, k = features.shape
    pos = np.arange(length, dtype=np.float32) / np.float32(sigma_px)
    # The exponent is bilinear in augmented features: with p = position/σ and
    # s = (|f|² + p²)/2, arg(a, b) = f_a·f_b + p_a·p_b − s_a − s_b = [f_a, p_a, −s_a, 1] ·
    # [f_b, p_b, 1, −s_b]: one matmul gives the whole argument, no (M, L, L) temporaries.
    # The right factor is built transposed, (M, K+3, L): with a transposed view as the
    # operand the product took twice as long (measured).
    minus_s = np.einsum("mlk,mlk->ml", features, features)
    minus_s += pos * pos
    minus_s *= -0.5
    left = np.empty((m, length, k + 3), np.float32)
    left[..., :k] = features
    left[..., k] = pos
    left[..., k + 1] = minus_s
    left[..., k + 2] = 1.0
    right = np.empty((m, k + 3, length), np.float32)
    right[:, :k] = features.transpose(0, 2, 1)
    right[:, k] = pos
    right[:, k + 1] = 1.0
    right[:, k + 2] = minus_s
    arg = np.matmul(left, right)
    flat = arg.reshape(-1, length)
    # Subnormal float32 values (exp of very negative arguments, and their products with small
    # Q) are 10-100x slower on x86: clamping first made exp() 80x faster and the matmuls 5x.
    cv2.max(flat, float(_LOG_TINY), dst=flat)
    cv2.exp(flat, flat)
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
        if parameters.num_classes < 2:
            raise InputError(f"CRF parameters: expected at least 2 classes, got "
                             f"{parameters.num_classes}")
        self.config = config
        self.params = parameters
        self._taps = _gaussian_taps(config.grid_theta_gamma)
        # A spatial Gaussian much narrower than a grid cell (the bundled model's tuned θγ is
        # 0.14 cells: off-centre taps 2e-11) leaves Q as it is to within 8e-11, so its filter
        # is skipped and Q is the spatial message (``_spatial_is_identity``).
        self._spatial_identity = _spatial_is_identity(self._taps)
        # pairwise_c = Σ_l μ[c, l]·(w_b,l·B_l + w_s,l·S_l) with B, S the normalised messages.
        # Both filters are normalised averages, so the last class's message is 1 − Σ of the
        # others' (Σ_l Q_l = 1): only C−1 classes are filtered, and the last column of each
        # mix becomes a per-class constant (``_mix_bias``).
        compat = parameters.compatibility.astype(np.float64)
        mix_b = compat * parameters.bilateral_weight.astype(np.float64)
        mix_s = compat * parameters.spatial_weight.astype(np.float64)
        self._mix = np.concatenate([mix_b[:, :-1] - mix_b[:, -1:], mix_s[:, :-1] - mix_s[:, -1:]],
                                   axis=1).astype(np.float32)  # (C, 2(C−1))
        self._mix_bias = (mix_b[:, -1] + mix_s[:, -1]).astype(np.float32)  # (C,)
        # Softmax stabiliser: messages are averages (≤ 1), so |pairwise| ≤ bound and the
        # unary's per-pixel maximum keeps exp() in range without a max() every iteration.
        self._bound = float(np.max(np.abs(compat) @ (np.abs(parameters.spatial_weight)
                                                     + np.abs(parameters.bilateral_weight))))

    def _check(self, unary: np.ndarray, rgb: np.ndarray, height: np.ndarray | None) -> None:
        c = self.params.num_classes
        if not isinstance(unary, np.ndarray) or unary.ndim != 3 or unary.shape[0] != c:
            raise InputError(f"unary: expected float32 ({c}, H, W) scores, got {describe_array(unary)}")
        h, w = unary.shape[1:]
        if not isinstance(rgb, np.ndarray) or rgb.shape != (h, w, 3):
            raise InputError(f"rgb: expected ({h}, {w}, 3) to match unary {unary.shape}, got "
                             f"{describe_array(rgb)}")
        if self.config.use_height and (not isinstance(height, np.ndarray) or height.shape != (h, w)):
            raise InputError(f"height: crf.use_height expects ({h}, {w}) to match unary "
                             f"{unary.shape}, got {describe_array(height)}")

    @staticmethod
    def _check_finite(unary: np.ndarray, unary_g: np.ndarray) -> None:
        """NaN would argmax to class 0 everywhere, silently. Every NaN/inf of the unary reaches
        its block mean, so the (f² times smaller) means are checked; the count only on error."""
        if np.isfinite(unary_g).all():
            return
        bad = int(np.count_nonzero(~np.isfinite(unary)))
        if bad:
            raise InputError(f"unary: expected finite scores, got {bad} NaN/inf values")
        raise InputError(f"unary: expected scores of magnitude below 1e37, got "
                         f"{float(np.abs(unary).max()):.3g}")

    def _grid_pairwise(self, unary_g: np.ndarray, feats: np.ndarray) -> np.ndarray:
        """Mean field on the grid. unary_g: (C, h, w) float32; feats (h, w, K) divided by θ.
        Returns the last iteration's pairwise term (C, h, w)."""
        cfg = self.config
        c, h, w = unary_g.shape
        k = c - 1
        rows = _line_kernels(feats, cfg.grid_theta_alpha)  # (h, w, w), symmetric
        cols = _line_kernels(np.ascontiguousarray(feats.transpose(1, 0, 2)),
                             cfg.grid_theta_alpha)  # (w, h, h), symmetric
        # The bilateral normaliser B(1)[y, x] = Σ_y' cols[x][y', y]·Σ_x' rows[y'][x', x] is
        # folded into column y of cols[x].
        row_sums = np.matmul(np.ones((1, w), np.float32), rows)  # (h, 1, w)
        cols /= np.matmul(np.ascontiguousarray(row_sums.transpose(2, 1, 0)), cols)  # (w, 1, h)
        # unary − shift − the mix's constant once; each iteration's logits are then one
        # subtraction (the first iteration has no pairwise term).
        stable = self._bound < 40.0
        first = unary_g - unary_g.max(axis=0, keepdims=True) if stable else unary_g
        base = first - self._mix_bias[:, None, None]
        logits = np.empty_like(unary_g)
        logits_2d = logits.reshape(c, h * w)
        total = np.empty((h, w), np.float32)
        messages = np.empty((2 * k, h, w), np.float32)  # [bilateral | spatial], normalised
        # Q of the first C−1 classes. With a spatial filter, each plane lies between r zero
        # rows, so that one OpenCV call is the spatial Gaussian (zero borders) of every plane;
        # without one, Q is written straight into the spatial half of the messages.
        if self._spatial_identity:
            q = messages[k:]
        else:
            r = len(self._taps) // 2
            inv_s = 1.0 / np.outer(_zero_border_sums(h, self._taps), _zero_border_sums(w, self._taps))
            inv_s = inv_s.astype(np.float32)
            q_padded = np.zeros((k, h + 2 * r, w), np.float32)
            q = q_padded[:, r:r + h]
        q_rows = q.transpose(1, 0, 2)  # (h, C−1, w) view: per row the (C−1, w) matrix
        across = np.empty((h, k, w), np.float32)  # bilateral after the horizontal pass
        across_t = np.empty((w, k, h), np.float32)
        down = np.empty((w, k, h), np.float32)
        pairwise = np.empty((c, h * w), np.float32)  # without _mix_bias
        for i in range(cfg.iterations_infer):
            if i == 0:
                logits[...] = first
            else:
                np.subtract(base, pairwise.reshape(c, h, w), out=logits)
            if not stable:
                logits -= logits.max(axis=0, keepdims=True)
            cv2.max(logits_2d, float(_LOG_TINY), dst=logits_2d)  # Q ≥ ~1e-12: no subnormals
            cv2.exp(logits_2d, logits_2d)
            np.add.reduce(logits, axis=0, out=total)
            np.divide(logits[:k], total, out=q)
            # bilateral: per row Q·K (K symmetric), then per column in the (w, C−1, h) layout
            # (BLAS is fastest with the C−1 classes as the rows of a product: measured)
            np.matmul(q_rows, rows, out=across)
            np.copyto(across_t, across.transpose(2, 1, 0))
            np.matmul(across_t, cols, out=down)
            np.copyto(messages[:k], down.transpose(1, 2, 0))
            if not self._spatial_identity:
                spatial = cv2.sepFilter2D(q_padded.reshape(-1, w), -1, self._taps, self._taps,
                                          borderType=cv2.BORDER_CONSTANT)
                np.multiply(spatial.reshape(k, h + 2 * r, w)[:, r:r + h], inv_s, out=messages[k:])
            _matmul_small(self._mix, messages.reshape(2 * k, h * w), pairwise)
        return (pairwise + self._mix_bias[:, None]).reshape(c, h, w)

    def _prepare(self, unary: np.ndarray, rgb: np.ndarray, height: np.ndarray | None):
        self._check(unary, rgb, height)
        cfg = self.config
        f = cfg.downsample
        unary = np.asarray(unary, np.float32)
        unary_g = _planes_block_mean(unary, f)  # (C, h, w)
        self._check_finite(unary, unary_g)
        rgb_g = _block_mean(rgb.astype(np.float32), f)
        feats = rgb_g / np.float32(cfg.theta_beta)
        if cfg.use_height:
            height_g = _block_mean(np.asarray(height, np.float32), f)
            feats = np.concatenate([feats, (height_g / np.float32(cfg.theta_height))[..., None]], -1)
        pairwise = self._grid_pairwise(unary_g, np.ascontiguousarray(feats, np.float32))
        return unary, rgb_g, pairwise

    def _guided_coefficients(self, rgb_g: np.ndarray, pairwise: np.ndarray) -> np.ndarray:
        """The colour-guided filter (He et al.) of −(P_c − P_last) on the grid, guide rgb_g
        (h, w, 3) / 255: box-averaged coefficients (4, C−1, h, w) = (a_r, a_g, a_b, b), so the
        filtered value at a pixel of colour I is a·I + b. pairwise: (C, h, w)."""
        cfg = self.config
        c, h, w = pairwise.shape
        k = c - 1
        r, eps = cfg.guide_radius_px, np.float32(cfg.guide_eps)
        # one box filter for every first-order statistic: I (3), I_i·I_j (6), p (k), I_i·p (3k)
        stats, inner = _padded_planes(9 + 4 * k, h, w, r)
        guide = inner[:3]
        np.multiply(rgb_g.transpose(2, 0, 1), np.float32(1.0 / 255.0), out=guide)
        for n, (i, j) in enumerate(_PAIRS):
            np.multiply(guide[i], guide[j], out=inner[3 + n])
        p = inner[9:9 + k]
        np.subtract(pairwise[-1], pairwise[:-1], out=p)
        np.multiply(guide[:, None], p[None], out=inner[9 + k:].reshape(3, k, h, w))
        mean = _box_padded(stats, r)
        mean_i, mean_p = mean[:3], mean[9:9 + k]
        corr_ip = mean[9 + k:].reshape(3, k, h, w)
        # Σ + eps·I per grid cell as its 6 entries (s11, s12, s13, s22, s23, s33), inverted by
        # the adjugate; all as stacked planes, a handful of array operations
        sigma = mean[3:9] - mean_i[_PAIR_I] * mean_i[_PAIR_J]
        sigma[_DIAGONAL] += eps
        adjugate = sigma[_ADJ_A] * sigma[_ADJ_B] - sigma[_ADJ_C] * sigma[_ADJ_D]
        inverse = adjugate / np.einsum("nhw,nhw->hw", sigma[:3], adjugate[:3])
        inverse = inverse[_SYMMETRIC]  # (3, 3, h, w)
        cov_ip = corr_ip - mean_i[:, None] * mean_p[None]  # (3, k, h, w)
        coef, coef_inner = _padded_planes(4 * k, h, w, r)
        a = coef_inner.reshape(4, k, h, w)
        np.einsum("ijhw,jkhw->ikhw", inverse, cov_ip, out=a[:3])
        np.subtract(mean_p, np.einsum("ikhw,ihw->khw", a[:3], mean_i), out=a[3])
        return _box_padded(coef, r).reshape(4, k, h, w)

    def _full_resolution(self, unary: np.ndarray, rgb: np.ndarray, rgb_g: np.ndarray,
                         pairwise: np.ndarray, want_logits: bool):
        """Guided upsampling of −pairwise relative to the last class, + unary, → labels (+logits).

        pairwise: (C, h, w) from ``_grid_pairwise``."""
        c = unary.shape[0]
        full_h, full_w = unary.shape[1:]
        coef = self._guided_coefficients(rgb_g, pairwise)
        _, _, h, w = coef.shape
        f = self.config.downsample
        guide_full = [np.multiply(g, np.float32(1.0 / 255.0), dtype=np.float32)
                      for g in cv2.split(np.ascontiguousarray(rgb))]
        logits = np.empty_like(unary) if want_logits else None
        if want_logits:
            logits[c - 1] = unary[c - 1]
        best = unary[c - 1].copy()
        labels = np.full((full_h, full_w), c - 1, np.uint8)
        scratch = np.empty((full_h, full_w), np.float32)
        up = np.empty((h * f, w * f), np.float32)
        up_view = up[:full_h, :full_w]
        for cls in range(c - 2, -1, -1):  # descending, so ties go to the lower index
            # score = a_r·R + a_g·G + a_b·B + b + unary, the coefficients bilinear from the grid
            score = logits[cls] if want_logits else scratch
            cv2.resize(coef[3, cls], (w * f, h * f), dst=up, interpolation=cv2.INTER_LINEAR)
            cv2.add(up_view, unary[cls], dst=score)
            for i in range(3):
                cv2.resize(coef[i, cls], (w * f, h * f), dst=up, interpolation=cv2.INTER_LINEAR)
                cv2.accumulateProduct(up_view, guide_full[i], score)
            # Running argmax in OpenCV element-wise calls (np.argmax and np.putmask are several
            # times slower): a pixel keeps its label unless score >= best (ties go to the lower
            # class, as np.argmax's do); max(lose, cls) is 255 or cls, and every label so far
            # is > cls.
            lose = cv2.compare(score, best, cv2.CMP_LT)
            cv2.min(labels, cv2.max(lose, cls), dst=labels)
            cv2.max(best, score, dst=best)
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
            return unary - pairwise
        return self._full_resolution(unary, rgb, rgb_g, pairwise, want_logits=True)[1]


_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_PAIR_I, _PAIR_J = (np.array(ix) for ix in zip(*_PAIRS))
_DIAGONAL = np.array([0, 3, 5])
# adjugate entry (c11, c12, c13, c22, c23, c33) = sigma[A]·sigma[B] − sigma[C]·sigma[D] with
# sigma = (s11, s12, s13, s22, s23, s33): c11 = s22·s33 − s23², c12 = s13·s23 − s12·s33, …
_ADJ_A, _ADJ_B, _ADJ_C, _ADJ_D = (np.array(ix) for ix in zip(
    (3, 5, 4, 4), (2, 4, 1, 5), (1, 4, 2, 3), (0, 5, 2, 2), (1, 2, 0, 4), (0, 3, 1, 1)))
_SYMMETRIC = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])


def _padded_planes(n: int, h: int, w: int, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """An (n, h + 2·radius, w) float32 buffer and its (n, h, w) interior, to fill for
    ``_box_padded``."""
    buffer = np.empty((n, h + 2 * radius, w), np.float32)
    return buffer, buffer[:, radius:radius + h]


def _box_padded(buffer: np.ndarray, radius: int) -> np.ndarray:
    """The (2r+1)² box mean (replicated borders) of every plane of a ``_padded_planes``
    buffer whose interior is filled: (n, h, w). The planes are stacked as one tall image, each
    with r replicated rows above and below, so one OpenCV call filters them all."""
    n, tall, w = buffer.shape
    r = radius
    h = tall - 2 * r
    buffer[:, :r] = buffer[:, r:r + 1]
    buffer[:, r + h:] = buffer[:, r + h - 1:r + h]
    return _box(buffer.reshape(n * tall, w), r).reshape(n, tall, w)[:, r:r + h]

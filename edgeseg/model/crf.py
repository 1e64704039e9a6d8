"""CRF-RNN: mean-field inference of a fully connected CRF as differentiable layers (thesis § 2.3).

Energy (eq. 2.10–2.12): unaries from the FCN plus pairwise potentials μ(l, l')·k(f_i, f_j),
k = w_s·k_spatial + w_b·k_bilateral. One mean-field iteration (fig. 2.12): message passing
(normalised filtering of Q by both kernels), class-wise weighting (learned w_s, w_b per class,
initialised 3 and 4), compatibility transform (learned C x C matrix μ, initialised −I, which
is the Potts model), local update (unary − pairwise), softmax.

Message passing, the one expensive step, runs on a grid ``downsample`` times coarser:
- spatial Gaussian: exactly, as two 1-D passes (a horizontal and a vertical depthwise
  convolution with the Gaussian taps out to 4σ);
- bilateral: ``"separable"`` — a horizontal then a vertical 1-D edge-aware pass, each a batch
  of small dense matrices (one per row / column) built from positions and colours (and height),
  so the whole filter is MatMuls; ``"exact"`` — the dense O(N²) kernel, for tests.
Each kernel is normalised so its rows sum to 1 (k·Q / k·1): weights scale averages of Q, as in
pydensecrf's normalised kernels. With ``downsample > 1`` the pairwise term of the last
iteration is brought back to full resolution by a colour-guided filter (He et al.'s guided
filter, coefficients on the grid, applied to the full-resolution image) and added to the
full-resolution unary, so labels snap to image edges. Everything is standard ONNX ops.
``edgeseg.runtime.crf`` implements the same algorithm in numpy/OpenCV.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from edgeseg.config.model import CRFConfig
from edgeseg.errors import InputError

# The exact kernel materialises (h·w)² weights: refuse images where that is unreasonable.
MAX_EXACT_PIXELS = 4096


def gaussian_taps(sigma_px: float) -> torch.Tensor:
    """1-D Gaussian weights exp(-d²/2σ²) for d = -R … R, R = ceil(4σ) (float32, not normalised)."""
    radius = max(1, math.ceil(4.0 * sigma_px))
    d = torch.arange(-radius, radius + 1, dtype=torch.float32)
    return torch.exp(-0.5 * (d / sigma_px) ** 2)


def _line_kernels(features: torch.Tensor, sigma_px: float) -> torch.Tensor:
    """Per-line bilateral matrices: features (M, L, K) already divided by their θ → (M, L, L).

    k[m, a, b] = exp(-((a − b)²/σ² + |f_a − f_b|²) / 2) along one row or column m.
    """
    length = features.shape[1]
    pos = torch.arange(length, dtype=features.dtype, device=features.device) / sigma_px
    d2 = (pos[:, None] - pos[None, :]) ** 2
    sq = (features * features).sum(-1)
    c2 = sq[:, :, None] + sq[:, None, :] - 2.0 * features @ features.transpose(1, 2)
    return torch.exp(-0.5 * (d2[None] + c2.clamp_min(0.0)))


def box_filter(x: torch.Tensor, radius: int) -> torch.Tensor:
    """Mean over a (2r+1)² window with replicated borders; NCHW → NCHW (same size).

    With a gradient to compute (training), as sums of 2r+1 shifted slices per axis: in a
    training step of the CRF stage ``avg_pool2d`` with its gradient took 3x as long at the
    radius and grid of the edge profiles (7x7 windows on 64x36 grids of 18 planes), 8 times
    per step. Otherwise (inference, ONNX export) ``avg_pool2d``: one graph node, not 4r.
    """
    k = 2 * radius + 1
    x = F.pad(x, (radius, radius, radius, radius), mode="replicate")
    if not x.requires_grad or torch.jit.is_tracing():
        return F.avg_pool2d(x, k, stride=1)
    height, width = x.shape[-2] - 2 * radius, x.shape[-1] - 2 * radius
    rows = x[..., :, 0:width]
    for j in range(1, k):
        rows = rows + x[..., :, j:j + width]
    out = rows[..., 0:height, :]
    for j in range(1, k):
        out = out + rows[..., j:j + height, :]
    return out / (k * k)


def _band_matrix(length: int, taps: torch.Tensor) -> torch.Tensor:
    """(length, length) T with T[i, j] = taps[i − j + R] (0 beyond the taps, R = len // 2):
    ``x @ T`` filters the last axis of x with ``taps``, zero borders, as ``conv2d`` does."""
    radius = taps.numel() // 2
    index = torch.arange(length, device=taps.device)
    offset = index[:, None] - index[None, :] + radius
    inside = (offset >= 0) & (offset < taps.numel())
    return torch.where(inside, taps[offset.clamp(0, taps.numel() - 1)], taps.new_zeros(()))


def guided_coefficients(p: torch.Tensor, guide: torch.Tensor, radius: int,
                        eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Colour guided filter coefficients (He et al.): q = Σ_k a_k·I_k + b, locally linear in I.

    p: (N, C, h, w) to filter; guide: (N, 3, h, w) in [0, 1]-scaled units. Returns box-averaged
    a (N, 3, C, h, w) and b (N, C, h, w), ready to be upsampled and applied to a finer guide.
    """
    n, c, h, w = p.shape
    mean_i = box_filter(guide, radius)
    pairs = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    prods = torch.stack([guide[:, i] * guide[:, j] for i, j in pairs], 1)
    cov = box_filter(prods, radius) - torch.stack([mean_i[:, i] * mean_i[:, j] for i, j in pairs], 1)
    s11, s12, s13, s22, s23, s33 = (cov[:, k] for k in range(6))
    s11, s22, s33 = s11 + eps, s22 + eps, s33 + eps
    # inverse of the symmetric 3x3 covariance by its adjugate
    c11, c12, c13 = s22 * s33 - s23 * s23, s13 * s23 - s12 * s33, s12 * s23 - s13 * s22
    c22, c23, c33 = s11 * s33 - s13 * s13, s12 * s13 - s11 * s23, s11 * s22 - s12 * s12
    det = s11 * c11 + s12 * c12 + s13 * c13
    inv = [[c11, c12, c13], [c12, c22, c23], [c13, c23, c33]]
    mean_p = box_filter(p, radius)
    ip = box_filter((guide[:, :, None] * p[:, None]).reshape(n, 3 * c, h, w), radius)
    cov_ip = ip.reshape(n, 3, c, h, w) - mean_i[:, :, None] * mean_p[:, None]
    a = torch.stack([sum(inv[i][j][:, None] * cov_ip[:, j] for j in range(3)) for i in range(3)], 1)
    a = a / det[:, None, None]
    b = mean_p - (a * mean_i[:, :, None]).sum(1)
    a = box_filter(a.reshape(n, 3 * c, h, w), radius).reshape(n, 3, c, h, w)
    return a, box_filter(b, radius)


class CRFRNN(nn.Module):
    """Mean-field CRF layer: forward(unary, image, height=None) → refined scores.

    unary: (N, C, H, W) float32 FCN scores (logits). image: (N, 3, H, W) float32 colours in
    8-bit units (any constant offset, e.g. the mean-subtracted network input: only differences
    matter). height: (N, 1, H, W) float32 in 8-bit units, required iff ``config.use_height``.
    Returns (N, C, H, W) logits; softmax gives Q. Runs ``iterations_train`` mean-field
    iterations in training mode and ``iterations_infer`` in eval mode.
    """

    def __init__(self, *, num_classes: int, config: CRFConfig) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.config = config
        self.spatial_weight = nn.Parameter(torch.full((num_classes,), config.spatial_weight_init))
        self.bilateral_weight = nn.Parameter(torch.full((num_classes,),
                                                        config.bilateral_weight_init))
        self.compatibility = nn.Parameter(-torch.eye(num_classes))
        taps = gaussian_taps(config.grid_theta_gamma)
        self.register_buffer("spatial_taps", taps, persistent=False)

    @property
    def iterations(self) -> int:
        """Mean-field iterations for the current mode (train / eval)."""
        return self.config.iterations_train if self.training else self.config.iterations_infer

    def _check(self, unary: torch.Tensor, image: torch.Tensor, height: torch.Tensor | None) -> None:
        if torch.jit.is_tracing():  # shapes are symbolic while exporting; checked in eager mode
            return
        if unary.dim() != 4 or unary.shape[1] != self.num_classes:
            raise InputError(f"unary: expected (N, {self.num_classes}, H, W) scores, got "
                             f"{tuple(unary.shape)}")
        n, _, h, w = unary.shape
        if tuple(image.shape) != (n, 3, h, w):
            raise InputError(f"image: expected (N, 3, H, W) = {(n, 3, h, w)} to match unary "
                             f"{tuple(unary.shape)}, got {tuple(image.shape)}")
        if self.config.use_height:
            if height is None or tuple(height.shape) != (n, 1, h, w):
                got = None if height is None else tuple(height.shape)
                raise InputError(f"height: crf.use_height expects (N, 1, H, W) = {(n, 1, h, w)} to "
                                 f"match unary {tuple(unary.shape)}, got {got}")

    def _spatial(self, x: torch.Tensor) -> torch.Tensor:
        """Unnormalised spatial Gaussian of NCHW ``x`` (zero borders): horizontal then vertical
        1-D pass.

        With a gradient to compute (training), as products with the banded matrices of the
        taps: the depthwise convolutions' backward on single-plane images took 10 of the 75 ms
        of an edge_dr CRF step (4 crops of 256x144, 5 iterations), the products are a few
        BLAS calls. Otherwise (inference, ONNX export) two convolutions: two graph nodes.
        """
        n, c, h, w = x.shape
        taps = self.spatial_taps
        if x.requires_grad and not torch.jit.is_tracing():
            return _band_matrix(h, taps).T @ (x @ _band_matrix(w, taps))
        r = taps.numel() // 2
        y = F.conv2d(x.reshape(n * c, 1, h, w), taps.view(1, 1, 1, -1), padding=(0, r))
        y = F.conv2d(y, taps.view(1, 1, -1, 1), padding=(r, 0))
        return y.reshape(n, c, h, w)

    def _features(self, image: torch.Tensor, height: torch.Tensor | None) -> torch.Tensor:
        cfg = self.config
        feats = image / cfg.theta_beta
        if cfg.use_height and height is not None:
            feats = torch.cat([feats, height / cfg.theta_height], dim=1)
        return feats.permute(0, 2, 3, 1)  # (N, h, w, K)

    def _bilateral_operator(self, feats: torch.Tensor):
        """The unnormalised bilateral filter on the grid, as a function of NCHW Q."""
        cfg = self.config
        n, h, w, k = feats.shape
        sigma = cfg.grid_theta_alpha
        if cfg.bilateral == "exact":
            if h * w > MAX_EXACT_PIXELS:
                raise InputError(f"crf.bilateral 'exact': expected at most {MAX_EXACT_PIXELS} grid "
                                 f"pixels, got {h}x{w}; use 'separable' or a larger downsample")
            ys, xs = torch.meshgrid(torch.arange(h, dtype=feats.dtype),
                                    torch.arange(w, dtype=feats.dtype), indexing="ij")
            pos = torch.stack([xs, ys], -1)[None].expand(n, h, w, 2) / sigma
            f = torch.cat([pos, feats], -1).reshape(n, h * w, k + 2)
            sq = (f * f).sum(-1)
            dense = torch.exp(-0.5 * (sq[:, :, None] + sq[:, None, :] - 2.0 * f @ f.transpose(1, 2))
                              .clamp_min(0.0))

            def apply_exact(q: torch.Tensor) -> torch.Tensor:
                c = q.shape[1]
                out = dense @ q.reshape(n, c, h * w).transpose(1, 2)
                return out.transpose(1, 2).reshape(n, c, h, w)

            return apply_exact
        rows = _line_kernels(feats.reshape(n * h, w, k), sigma)  # (N·h, w, w)
        cols = _line_kernels(feats.transpose(1, 2).reshape(n * w, h, k), sigma)  # (N·w, h, h)

        def apply_separable(q: torch.Tensor) -> torch.Tensor:
            c = q.shape[1]
            t = q.permute(0, 2, 3, 1).reshape(n * h, w, c)
            t = (rows @ t).reshape(n, h, w, c).transpose(1, 2).reshape(n * w, h, c)
            t = (cols @ t).reshape(n, w, h, c)
            return t.permute(0, 3, 2, 1)

        return apply_separable

    def forward(self, unary: torch.Tensor, image: torch.Tensor,
                height: torch.Tensor | None = None) -> torch.Tensor:
        self._check(unary, image, height)
        cfg = self.config
        f = cfg.downsample
        full_h, full_w = unary.shape[2], unary.shape[3]
        if f > 1:
            pool = lambda x: F.avg_pool2d(x, f, f, ceil_mode=True, count_include_pad=False)  # noqa: E731
            unary_g, image_g = pool(unary), pool(image)
            height_g = pool(height) if height is not None else None
        else:
            unary_g, image_g, height_g = unary, image, height
        bilateral = self._bilateral_operator(self._features(image_g, height_g))
        ones = torch.ones_like(unary_g[:, :1])
        bilateral_norm = 1.0 / bilateral(ones)
        spatial_norm = 1.0 / self._spatial(ones)
        compat = self.compatibility[:, :, None, None]
        w_s = self.spatial_weight.view(1, -1, 1, 1)
        w_b = self.bilateral_weight.view(1, -1, 1, 1)
        q = torch.softmax(unary_g, dim=1)
        pairwise = torch.zeros_like(unary_g)
        for _ in range(self.iterations):
            message = w_b * bilateral(q) * bilateral_norm + w_s * self._spatial(q) * spatial_norm
            pairwise = F.conv2d(message, compat)  # Σ_l' μ(l, l') · message_l'
            q = torch.softmax(unary_g - pairwise, dim=1)
        if f == 1:
            return unary_g - pairwise
        a, b = guided_coefficients(-pairwise, image_g / 255.0, cfg.guide_radius_px, cfg.guide_eps)
        n, c = b.shape[:2]
        up = lambda x: F.interpolate(x, scale_factor=float(f), mode="bilinear",  # noqa: E731
                                     align_corners=False)[:, :, :full_h, :full_w]
        a_full = up(a.reshape(n, 3 * c, a.shape[-2], a.shape[-1])).reshape(n, 3, c, full_h, full_w)
        guide = image / 255.0
        refined = up(b) + unary
        for k in range(3):
            refined = refined + a_full[:, k] * guide[:, k:k + 1]
        return refined

"""Procedural textures, vectorised: tileable noise tiles sampled with ``cv2.remap``.

A ``TextureBank`` holds a few 256x256 tileable noise images made once per run from the seed
(1/f^beta spectra through an inverse FFT: periodic by construction, so ``BORDER_WRAP``
sampling shows no seams). A pixel's texture is a bilinear lookup at its surface coordinates
in metres divided by the part's tile size, so shading half a million pixels costs a few
remaps instead of per-pixel Python. Every tile is zero-mean with unit standard deviation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

TILE_PX = 256
# remap needs both map dimensions below SHRT_MAX: 1-D lookups are reshaped to rows of this.
_ROW = 4096


def _spectral_tile(rng: np.random.Generator, beta: float, stretch: tuple[float, float] = (1, 1)
                   ) -> np.ndarray:
    """A tileable noise tile, float32 (TILE_PX, TILE_PX), zero mean, unit std.

    beta: spectral falloff (amplitude ∝ 1 / f^beta; larger = smoother).
    stretch: (u, v) frequency scaling; (8, 1) makes streaks along u (wood grain).
    """
    fy = np.fft.fftfreq(TILE_PX)[:, None] * stretch[1]
    fx = np.fft.rfftfreq(TILE_PX)[None, :] * stretch[0]
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    amplitude = 1.0 / f**beta
    amplitude[0, 0] = 0.0
    phase = rng.uniform(0, 2 * np.pi, amplitude.shape)
    spectrum = amplitude * np.exp(1j * phase) * rng.rayleigh(1.0, amplitude.shape)
    tile = np.fft.irfft2(spectrum, s=(TILE_PX, TILE_PX))
    tile = (tile - tile.mean()) / (tile.std() + 1e-12)
    return tile.astype(np.float32)


@dataclass(frozen=True)
class TextureBank:
    """The run's noise tiles: ``fine`` (grain of painted or fabric surfaces), ``concrete``,
    ``stain`` (large blotches), ``wood`` (streaks along u)."""

    fine: np.ndarray
    concrete: np.ndarray
    stain: np.ndarray
    wood: np.ndarray

    @classmethod
    def create(cls, seed: int) -> TextureBank:
        """Deterministic tiles for ``seed``."""
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x7E87]))
        return cls(fine=_spectral_tile(rng, 1.1), concrete=_spectral_tile(rng, 1.4),
                   stain=_spectral_tile(rng, 2.6), wood=_spectral_tile(rng, 1.3, (10.0, 0.7)))


def sample_tile(tile: np.ndarray, u_m: np.ndarray, v_m: np.ndarray, *,
                tile_m: np.ndarray | float | None = None,
                texels_per_m: np.ndarray | float | None = None,
                offset_u: np.ndarray | float = 0.0, offset_v: np.ndarray | float = 0.0
                ) -> np.ndarray:
    """Bilinear, wrapped lookup of ``tile`` at surface coordinates (u_m, v_m) in metres.

    tile_m: metres covered by one tile, or ``texels_per_m`` = TILE_PX / tile_m (scalar or
    per sample); offset_u/v: texel offsets (decorrelate parts that share a tile).
    Returns float32 (N,).
    """
    if texels_per_m is None:
        if tile_m is None:
            raise ValueError("expected tile_m or texels_per_m, got neither")
        texels_per_m = np.float32(TILE_PX) / np.asarray(tile_m, np.float32)
    n = u_m.shape[0]
    if n == 0:
        return np.zeros(0, np.float32)
    rows = -(-n // _ROW)
    maps = np.zeros((2, rows * _ROW), np.float32)
    for k, (coord, offset) in enumerate(((u_m, offset_u), (v_m, offset_v))):
        view = maps[k, :n]
        np.multiply(coord, texels_per_m, out=view)
        view += np.asarray(offset, np.float32)
        # Fold into [0, TILE_PX): remap keeps texel positions in 16 bit, and its wrap-around
        # border path is slow. floor() is ~10x faster than np.remainder on float32.
        view -= np.floor(view * np.float32(1.0 / TILE_PX)) * np.float32(TILE_PX)
    out = cv2.remap(tile, maps[0].reshape(rows, _ROW), maps[1].reshape(rows, _ROW),
                    cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape(-1)[:n]


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """Smooth random field, float32 ``shape``, about zero mean and unit std, ``cells`` blobs
    across the longer side (bicubic upsampling of a coarse Gaussian grid)."""
    h, w = shape
    gh = max(2, int(round(cells * h / max(h, w))) + 1)
    gw = max(2, int(round(cells * w / max(h, w))) + 1)
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)

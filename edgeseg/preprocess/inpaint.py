"""Hole filling: Navier–Stokes inpainting on a downsampled image (thesis § 4.1, fig. 4.2).

The expensive inpainting runs on a ``scale``-times image (0.25 in the thesis) with radius 3;
the result is upsampled and used only at the holes of the full-resolution image, so every
valid value stays bit-identical.

Speed (the H-only encoding spends most of its time here): few full-resolution passes, each
one SIMD OpenCV call, run in row bands on two cores (``row_bands``); the result does not
depend on the number of bands.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeseg.errors import InputError, describe_array
from edgeseg.preprocess.row_bands import default_band_count, run_in_row_bands, split_rows

# Thresholding at -inf with "value > threshold" is false for NaN (and -inf, which is not a
# measurement either): one pass that turns holes into weights. An all-ones float32 (a NaN bit
# pattern) as the "true" value gives a 32-bit AND mask that zeroes the holes and keeps every
# other bit as it was.
_BELOW_ALL = float("-inf")
_ALL_BITS = float(np.frombuffer(np.uint32(0xFFFFFFFF).tobytes(), np.float32)[0])


class NoValidValuesError(InputError):
    """A channel to fill has no measured value at all (nothing to inpaint from)."""


def inpaint_holes(image: np.ndarray, scale: float = 0.25, radius_px: float = 3.0,
                  holes: np.ndarray | None = None, bands: int | None = None) -> np.ndarray:
    """Fill the holes of a float32 (H, W) or (H, W, C) image; valid pixels are unchanged.

    holes: NaN pixels are always holes; an optional bool mask (the image's shape, or (H, W)
        shared by all channels) marks more pixels whose values are then replaced.
    bands: row bands run in parallel (default: one per core, at most 2, from
        ``row_bands.MIN_BAND_PIXELS`` pixels on); the result does not depend on it.
    Each channel is inpainted on its own (thesis: "processes each color channel
    separately"); resampling runs on all channels at once. Returns a new array without NaN.
    Values must be finite or NaN (an infinity is no measurement: it is kept, but a +inf
    spreads into nearby holes). Raises ``InputError`` (``NoValidValuesError``) when a channel
    has no valid value at all.
    """
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.dtype != np.float32:
        raise InputError(f"expected a float32 image (H, W) or (H, W, C) with NaN holes, got "
                         f"{describe_array(image)}")
    if holes is not None and (holes.shape not in (image.shape, image.shape[:2])
                              or holes.dtype != np.bool_):
        raise InputError(f"holes: expected a bool mask of shape {image.shape} or "
                         f"{image.shape[:2]}, got {describe_array(holes)}")
    if image.size == 0:
        return image.copy()
    filler = HoleFiller(image.shape, scale, radius_px, bands)
    if holes is None:
        def measure(r0: int, r1: int) -> None:
            filler.values[r0:r1] = image[r0:r1]
            filler.measure(r0, r1)

        run_in_row_bands(measure, filler.bands)
    else:  # rare (extra holes): mark them as NaN first, on one thread
        filler.values[...] = image
        if holes.ndim < image.ndim:
            holes = np.broadcast_to(holes[..., None], image.shape)
        filler.values[holes] = np.nan
        run_in_row_bands(filler.measure, filler.bands)
    if filler.inpaint():
        run_in_row_bands(filler.fill, filler.bands)
    return filler.values


class HoleFiller:
    """Fills the NaN holes of one image in place, in three steps.

    1. ``measure(r0, r1)`` for every row band, once the caller has written the band's values
       (NaN = hole) into ``values[r0:r1]``: records the holes and the band's block means.
    2. ``inpaint()``: NS inpainting of the small image where a block had no measured value.
    3. ``fill(r0, r1)`` for every band: upsampled values into the band's holes only.
    Steps 1 and 3 of different bands are independent, so the caller may run them in parallel
    (``run_in_row_bands(filler.measure, filler.bands)``) and fuse its own per-band work into
    them (the H encoding computes each band's height right before measuring it, while the
    band is in cache, and converts it to 8 bit right after filling it).

    values: float32 (H, W[, C]), the image; NaN-free after step 3.
    holes: uint8 like values, 255 where the image had a hole (filled in step 3), 0 where its
        value is kept bit for bit. Complete after step 1.

    Block means: with a tiling power-of-two factor k ≥ 4 (scale 0.25 on 960x540, 512x424,
    320x180, ...) the image is first halved by a plain 2x2 area average, in which a cell with a
    hole becomes a hole, and each small pixel is the mean of the measured cells of its k x k
    block: one pass at full resolution instead of four, and OpenCV's fastest resize. A channel
    without any complete cell (interlaced rows, very sparse returns) falls back to the mean
    of each block's measured pixels, computed in step 2 on one thread. Other scales: that
    per-pixel mean (area weights), on one band.
    """

    def __init__(self, shape: tuple[int, ...], scale: float = 0.25, radius_px: float = 3.0,
                 bands: int | None = None) -> None:
        if not 0 < scale <= 1:
            raise InputError(f"scale: expected a value in (0, 1], got {scale}")
        if len(shape) not in (2, 3) or min(shape) < 1:
            raise InputError(f"expected a non-empty image shape (H, W) or (H, W, C), got {shape}")
        if bands is not None and (not isinstance(bands, int) or bands < 1):
            raise InputError(f"bands: expected None or an integer >= 1, got {bands!r}")
        h, w = shape[:2]
        self.shape = tuple(shape)
        self.radius_px = float(radius_px)
        self.size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
        self.factor = _tiling_factor((h, w), self.size)
        self.bands = (split_rows(h, bands or default_band_count(h * w), self.factor) if self.factor
                      else [(0, h)])
        self.values = np.empty(shape, np.float32)
        self.holes = np.empty(shape, np.uint8)
        small_shape = (self.size[1], self.size[0], *shape[2:])
        self._total = np.empty(small_shape, np.float32)
        self._weight = np.empty(small_shape, np.float32)
        self._small: np.ndarray | None = None

    def measure(self, r0: int, r1: int) -> None:
        """Step 1 for rows [r0, r1), a band of ``bands``: its holes and block means."""
        band = self.values[r0:r1]
        # Elementwise passes see channels as columns (single-channel calls suit OpenCV).
        cv2.compare(_flat(band), _flat(band), cv2.CMP_NE, dst=_flat(self.holes[r0:r1]))
        k = self.factor
        s0, s1 = (r0 // k, r1 // k) if k else (0, self.size[1])
        if k >= 4:  # at 2x the halving would save nothing and turn every cell with a hole
            band = _halve(band)  # into a small hole
            k //= 2
        self._block_means(band, k, s0, s1)

    def _block_means(self, band: np.ndarray, factor: int, s0: int, s1: int) -> None:
        """NaN-aware means of ``band`` into small rows [s0, s1): measured values / their count."""
        flat = _flat(band)
        keep = cv2.threshold(flat, _BELOW_ALL, _ALL_BITS, cv2.THRESH_BINARY)[1]
        zero_filled = cv2.bitwise_and(flat, keep).reshape(band.shape)
        measured = cv2.threshold(flat, _BELOW_ALL, 1.0, cv2.THRESH_BINARY)[1].reshape(band.shape)
        size = (self.size[0], s1 - s0)
        _block_mean(zero_filled, factor, size, self._total[s0:s1])
        _block_mean(measured, factor, size, self._weight[s0:s1])

    def inpaint(self) -> bool:
        """Step 2. Returns False when the image has no hole (step 3 is then not needed).

        Raises ``NoValidValuesError`` when a channel has no measured value at all.
        """
        # Block means of exact 0/1 weights are all 1.0 exactly when there is no hole.
        if self._weight.min() == 1.0:
            return False
        per_channel = self._weight.reshape(self.size[0] * self.size[1], -1)
        if self.factor >= 4 and (per_channel.max(axis=0) == 0).any():
            # No complete 2x2 cell in some channel: use every measured pixel instead (values
            # still hold the NaN-marked image; holes are not filled before step 3).
            self._block_means(self.values, self.factor, 0, self.size[1])
        self._small = _inpaint_small(self._total, self._weight, self.radius_px)
        return True

    def fill(self, r0: int, r1: int) -> None:
        """Step 3 for rows [r0, r1): the upsampled small image, written into holes only."""
        if self._small is None:
            raise RuntimeError("HoleFiller.fill called before inpaint() found holes")
        up = _upsample_rows(self._small, self.shape[:2], self.factor, r0, r1)
        cv2.copyTo(_flat(up), _flat(self.holes[r0:r1]), _flat(self.values[r0:r1]))


def _flat(x: np.ndarray) -> np.ndarray:
    """(rows, W[, C]) as a single-channel (rows, W*C) view (x must be C-contiguous)."""
    return x.reshape(x.shape[0], -1)


def _tiling_factor(shape: tuple[int, int], size: tuple[int, int]) -> int:
    """k when the small image's pixels are k x k blocks tiling the image, k a power of 2; else 0."""
    h, w = shape
    k = w // size[0]
    if k < 1 or k & (k - 1) or size[0] * k != w or size[1] * k != h:
        return 0
    return k


def _block_mean(band: np.ndarray, factor: int, size: tuple[int, int], out: np.ndarray) -> None:
    """Area-average ``band`` to ``size`` (w, h) into ``out``: halvings when ``factor`` allows."""
    if factor <= 1:
        cv2.resize(band, size, dst=out, interpolation=cv2.INTER_AREA)
        return
    x = band
    while factor > 2:
        x = cv2.resize(x, (x.shape[1] // 2, x.shape[0] // 2), interpolation=cv2.INTER_AREA)
        factor //= 2
    cv2.resize(x, size, dst=out, interpolation=cv2.INTER_AREA)


def _inpaint_small(total: np.ndarray, weight: np.ndarray, radius_px: float) -> np.ndarray:
    """Block means of the measured values, NS-inpainted where a block had none."""
    total = total if total.ndim == 3 else total[..., None]
    weight = weight if weight.ndim == 3 else weight[..., None]
    filled = []
    for c in range(total.shape[2]):
        empty = weight[..., c] < 1e-6
        if empty.all():
            raise NoValidValuesError(f"expected channel {c} to have some valid values to "
                                     "inpaint from, got only holes")
        small = total[..., c] / np.maximum(weight[..., c], np.float32(1e-6))
        if empty.any():
            small = _inpaint_ns(small, empty.view(np.uint8), radius_px)
        filled.append(small)
    return filled[0] if len(filled) == 1 else cv2.merge(filled)


def _inpaint_ns(image: np.ndarray, mask: np.ndarray, radius_px: float) -> np.ndarray:
    """OpenCV's Navier–Stokes inpainting, also for images 1 or 2 pixels thin.

    ``cv2.inpaint`` reads out of bounds on a single row or column (holes left as NaN, results
    that change from call to call), so thin images are edge-padded to 3 first and cropped.
    """
    h, w = image.shape
    if h >= 3 and w >= 3:
        return cv2.inpaint(image, mask, float(radius_px), cv2.INPAINT_NS)
    pad_y, pad_x = max(0, 3 - h), max(0, 3 - w)
    padded = cv2.copyMakeBorder(image, 0, pad_y, 0, pad_x, cv2.BORDER_REPLICATE)
    padded_mask = cv2.copyMakeBorder(mask, 0, pad_y, 0, pad_x, cv2.BORDER_REPLICATE)
    return cv2.inpaint(padded, padded_mask, float(radius_px), cv2.INPAINT_NS)[:h, :w].copy()


def _upsample_rows(small: np.ndarray, shape: tuple[int, int], factor: int, r0: int, r1: int
                   ) -> np.ndarray:
    """Rows [r0, r1) of the bilinear upsampling of ``small`` to ``shape`` (H, W).

    With a tiling factor, only the small rows those rows need (plus one on each side, so the
    border handling of the resize never reaches them) are upsampled; the values equal those of
    the whole upsampled image because the scale, hence every sample position, is the same.
    """
    h, w = shape
    if not factor:
        return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)[r0:r1]
    a, b = max(0, r0 // factor - 1), min(small.shape[0], -(-r1 // factor) + 1)
    up = cv2.resize(small[a:b], (w, (b - a) * factor), interpolation=cv2.INTER_LINEAR)
    return up[r0 - a * factor:r1 - a * factor]


def _halve(band: np.ndarray) -> np.ndarray:
    """2x2 area average of (rows, W[, C]); a cell with a NaN becomes NaN. Keeps the channels."""
    half = cv2.resize(band, (band.shape[1] // 2, band.shape[0] // 2),
                      interpolation=cv2.INTER_AREA)
    return half.reshape(band.shape[0] // 2, band.shape[1] // 2, *band.shape[2:])

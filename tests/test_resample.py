"""The colour resampling of the scale stage (``preprocess.resample.area_shrink``): block means
rounded, as OpenCV's INTER_AREA gives them, at every factor."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edgeseg.preprocess.resample import area_shrink


def _block_means(image: np.ndarray, f: int) -> np.ndarray:
    """Independent oracle: float64 means of the f x f blocks, rounded half up."""
    h, w = image.shape[:2]
    blocks = image.reshape(h // f, f, w // f, f, -1).astype(np.float64)
    return np.floor(blocks.mean(axis=(1, 3)) + 0.5).astype(np.uint8).reshape(
        (h // f, w // f) + image.shape[2:])


@pytest.mark.parametrize("f", [3, 5, 7, 9])
@pytest.mark.parametrize("channels", [None, 1, 3, 4])
def test_odd_factors_give_the_rounded_block_means(f: int, channels: int | None) -> None:
    rng = np.random.default_rng(f)
    shape = (f * 23, f * 37) + (() if channels is None else (channels,))
    image = rng.integers(0, 256, shape, dtype=np.uint8)
    image[:f, :f] = 255  # saturated blocks and constant ones round exactly
    image[f:2 * f, :f] = 0
    got = area_shrink(image, (37, 23))
    expected = _block_means(image, f)
    np.testing.assert_array_equal(got, expected.reshape(got.shape))
    np.testing.assert_array_equal(got, cv2.resize(image, (37, 23), interpolation=cv2.INTER_AREA))


def test_every_sum_of_nine_rounds_like_inter_area() -> None:
    """A 3x3 block's sum takes every value 0…2295 somewhere in this image."""
    sums = np.arange(0, 9 * 255 + 1)
    base, rest = np.divmod(sums, 9)  # rest pixels of base + 1, the others base
    blocks = np.where(np.arange(9)[None, :] < rest[:, None], base[:, None] + 1, base[:, None])
    image = blocks.reshape(-1, 3, 3).transpose(1, 0, 2).reshape(3, -1).astype(np.uint8)
    got = area_shrink(image, (len(sums), 1))
    np.testing.assert_array_equal(got[0], np.floor(sums / 9 + 0.5).astype(np.uint8))
    np.testing.assert_array_equal(got, cv2.resize(image, (len(sums), 1), interpolation=cv2.INTER_AREA))


@pytest.mark.parametrize("size, dsize", [((360, 640), (320, 180)), ((720, 1280), (320, 180)),
                                         ((540, 960), (300, 170)), ((540, 960), (480, 180))])
def test_other_factors_are_inter_area(size: tuple[int, int], dsize: tuple[int, int]) -> None:
    image = np.random.default_rng(1).integers(0, 256, size + (3,), dtype=np.uint8)
    np.testing.assert_array_equal(area_shrink(image, dsize),
                                  cv2.resize(image, dsize, interpolation=cv2.INTER_AREA))

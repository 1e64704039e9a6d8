import numpy as np
import pytest

from edgeseg.errors import InputError
from edgeseg.preprocess import inpaint_holes


def _holey(shape, seed=0):
    rng = np.random.default_rng(seed)
    image = rng.normal(size=shape).astype(np.float32).cumsum(axis=1).astype(np.float32)
    image[rng.random(shape) < 0.1] = np.nan
    image[20:60, 30:90] = np.nan  # a large hole
    image[:, :3] = np.nan  # a border hole
    return image


@pytest.mark.parametrize("shape", [(120, 160), (121, 157), (120, 160, 3)])
def test_valid_pixels_are_bit_identical_and_every_hole_is_filled(shape):
    image = _holey(shape)
    filled = inpaint_holes(image, scale=0.25, radius_px=3.0)
    valid = ~np.isnan(image)
    assert filled.dtype == np.float32 and filled.shape == image.shape
    assert np.array_equal(filled[valid].view(np.uint32), image[valid].view(np.uint32))
    assert not np.isnan(filled).any()


def test_filled_values_follow_the_surroundings():
    ramp = np.tile(np.linspace(0, 10, 200, dtype=np.float32), (100, 1))
    holey = ramp.copy()
    holey[40:60, 90:110] = np.nan
    filled = inpaint_holes(holey)
    assert np.abs(filled[40:60, 90:110] - ramp[40:60, 90:110]).max() < 0.5
    assert np.isnan(holey).sum() == 400 and inpaint_holes(ramp).tolist() == ramp.tolist()


def test_input_is_not_modified():
    image = _holey((64, 64))
    copy = image.copy()
    inpaint_holes(image)
    assert np.array_equal(np.isnan(image), np.isnan(copy))


@pytest.mark.parametrize("image, message", [
    (np.full((20, 20), np.nan, np.float32), "only holes"),
    (np.zeros((20, 20), np.float64), "expected a float32 image"),
    (np.zeros((2, 20, 20, 1), np.float32), "expected a float32 image"),
])
def test_bad_inputs(image, message):
    with pytest.raises(InputError, match=message):
        inpaint_holes(image)

import numpy as np
import pytest

from edgeseg.errors import InputError
from edgeseg.preprocess import inpaint_holes
from edgeseg.preprocess.inpaint import HoleFiller
from edgeseg.preprocess.row_bands import run_in_row_bands, split_rows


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


@pytest.mark.parametrize("shape", [(120, 160), (120, 160, 2), (424, 512), (180, 320, 3)])
def test_result_does_not_depend_on_the_number_of_row_bands(shape):
    image = _holey(shape, seed=3)
    one = inpaint_holes(image, bands=1)
    for bands in (2, 3, 5):
        assert np.array_equal(inpaint_holes(image, bands=bands).view(np.uint32),
                              one.view(np.uint32))


def test_a_block_is_the_mean_of_its_complete_cells():
    # 0.25x of 8x8: two 4x4 blocks per axis. Top-left block: one complete 2x2 cell of 1.0,
    # a cell of 5.0 with one hole (dropped), two cells without values -> small value 1.0.
    image = np.full((8, 8), 7.0, np.float32)
    image[:4, :4] = np.nan
    image[0:2, 0:2] = 1.0
    image[0:2, 2:4] = 5.0
    image[0, 3] = np.nan
    filler = HoleFiller(image.shape, scale=0.25, bands=1)
    filler.values[...] = image
    filler.measure(0, 8)
    assert filler.inpaint()
    filler.fill(0, 8)
    assert np.array_equal(filler.holes > 0, np.isnan(image))
    # Bilinear upsampling of [[1, 7], [7, 7]] at row 2, column 1: 1/8 of the way to row 1.
    assert filler.values[2, 1] == pytest.approx(1.0 + 6.0 * 0.125, abs=1e-6)
    assert np.array_equal(filler.values[~np.isnan(image)], image[~np.isnan(image)])


def test_extra_holes_are_replaced_and_the_rest_kept():
    ramp = np.tile(np.linspace(0, 10, 160, dtype=np.float32), (120, 1))
    marked = np.zeros(ramp.shape, bool)
    marked[50:70, 60:100] = True
    ramp_with_spike = ramp.copy()
    ramp_with_spike[marked] = 1e6  # a bad measurement the caller knows about
    filled = inpaint_holes(ramp_with_spike, holes=marked)
    assert np.array_equal(filled[~marked], ramp[~marked])
    assert np.abs(filled[marked] - ramp[marked]).max() < 0.5
    with pytest.raises(InputError, match="holes: expected a bool mask"):
        inpaint_holes(ramp, holes=marked[:10])


def test_row_bands_cover_the_rows_on_block_edges():
    assert split_rows(540, 2, 4) == [(0, 272), (272, 540)]
    assert split_rows(10, 4, 4) == [(0, 4), (4, 8), (8, 10)]
    assert split_rows(7, 1) == [(0, 7)]
    for n, count, align in [(540, 3, 4), (1, 2, 4), (135, 2, 1)]:
        bands = split_rows(n, count, align)
        assert bands[0][0] == 0 and bands[-1][1] == n
        assert all(b0[1] == b1[0] for b0, b1 in zip(bands, bands[1:]))
        assert all(a % align == 0 for a, _ in bands)
    with pytest.raises(ValueError, match="count >= 1"):
        split_rows(10, 0)


def test_a_failing_band_fails_the_run_after_all_bands_finished():
    done = []

    def task(r0, r1):
        if r0 == 0:
            raise RuntimeError("band 0 failed")
        done.append(r0)

    with pytest.raises(RuntimeError, match="band 0 failed"):
        run_in_row_bands(task, [(0, 5), (5, 10)])
    assert done == [5]


def test_sparse_returns_without_complete_cells_are_still_filled():
    # One value per 2x2 cell: the fast block means see only holes and fall back per pixel.
    image = np.full((64, 96), np.nan, np.float32)
    image[::2, ::2] = np.linspace(0, 1, 32 * 48, dtype=np.float32).reshape(32, 48)
    filled = inpaint_holes(image)
    assert not np.isnan(filled).any()
    assert np.array_equal(filled[::2, ::2], image[::2, ::2])
    lone = np.full((8, 8), np.nan, np.float32)
    lone[3, 5] = 2.0
    assert np.array_equal(inpaint_holes(lone), np.full((8, 8), 2.0, np.float32))


@pytest.mark.parametrize("shape", [(1, 19), (19, 1), (2, 13), (1, 1), (5, 7)])
def test_thin_images_fill_deterministically(shape):
    # cv2.inpaint reads out of bounds on 1-pixel-thin images unless padded.
    image = np.arange(1, 1 + np.prod(shape), dtype=np.float32).reshape(shape)
    flat = image.reshape(-1)
    flat[[i for i in (3, 10) if i < flat.size - 1]] = np.nan
    results = [inpaint_holes(image, scale=1.0, bands=b) for b in (1, 2, 1, 2)]
    assert not np.isnan(results[0]).any()
    assert all(np.array_equal(r, results[0]) for r in results)


def test_empty_images_and_bad_band_counts():
    assert inpaint_holes(np.zeros((0, 5), np.float32)).shape == (0, 5)
    with pytest.raises(InputError, match="bands: expected None or an integer >= 1, got 0"):
        inpaint_holes(_holey((16, 16)), bands=0)


def test_small_frames_run_in_one_band_large_ones_in_one_per_core():
    """Below row_bands.MIN_BAND_PIXELS the hand-offs cost more than a second band saves."""
    from edgeseg.preprocess.inpaint import HoleFiller
    from edgeseg.preprocess.row_bands import MIN_BAND_PIXELS, default_band_count

    assert HoleFiller((180, 320)).bands == [(0, 180)]
    assert HoleFiller((540, 960)).bands == [(0, 540)]
    large = HoleFiller((1080, 1920)).bands
    assert len(large) == default_band_count() and large[0][0] == 0 and large[-1][1] == 1080
    assert default_band_count(MIN_BAND_PIXELS - 1) == 1
    assert default_band_count(MIN_BAND_PIXELS) == default_band_count()

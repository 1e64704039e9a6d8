import numpy as np
import pytest

from edgeseg.errors import InputError
from edgeseg.io import load_frame, read_depth_png, read_pcd, write_depth_png, write_pcd
from edgeseg.io.pcd import lzf_decompress

from .conftest import DATA


def test_reads_real_binary_compressed_pcd_with_all_fields(mosd):
    cloud = mosd["test0"]
    assert (cloud.width, cloud.height) == (640, 480)
    assert set(cloud.fields) == {"label", "x", "y", "z", "rgba"}
    labels = cloud.fields["label"]
    assert labels.dtype == np.uint32 and labels.shape == (480, 640)
    assert {0, 1, 20, 30} <= set(np.unique(labels).tolist())
    points = cloud.points()
    valid = np.isfinite(points[..., 2])
    # Labels 0 mark the cropped-away points, exactly the NaN ones.
    assert not valid[labels == 0].any() and valid[labels > 0].all()
    assert 0.5 < np.nanmin(points[..., 2]) < np.nanmax(points[..., 2]) < 1.5
    rgb = cloud.rgb()
    assert rgb.dtype == np.uint8 and rgb.shape == (480, 640, 3) and rgb.std() > 10


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_pcd_write_read_round_trip(tmp_path, data):
    rng = np.random.default_rng(1)
    fields = {"x": rng.normal(size=(3, 4)).astype(np.float32),
              "y": rng.normal(size=(3, 4)).astype(np.float32),
              "z": rng.uniform(1, 2, (3, 4)).astype(np.float32),
              "label": rng.integers(0, 50, (3, 4)).astype(np.uint32)}
    fields["x"][1, 2] = np.nan
    path = write_pcd(tmp_path / f"c_{data}.pcd", fields, data=data)
    cloud = read_pcd(path)
    for name, array in fields.items():
        np.testing.assert_array_equal(cloud.fields[name], array)
        assert cloud.fields[name].dtype == array.dtype


def test_lzf_back_references():
    # "abcabcabcabc": literal "abc" then a back reference of length 9 at distance 3 (overlapping).
    stream = bytes([2]) + b"abc" + bytes([(7 << 5) | 0, 0, 2])
    assert lzf_decompress(stream, 12) == b"abcabcabcabc"
    with pytest.raises(InputError, match="expected 13 decompressed bytes, got 12"):
        lzf_decompress(stream, 13)
    with pytest.raises(InputError, match="back reference before start"):
        lzf_decompress(bytes([(1 << 5) | 0, 5]), 4)


def test_truncated_pcd_is_an_input_error(tmp_path):
    blob = (DATA / "mosd" / "test0.pcd").read_bytes()
    (tmp_path / "cut.pcd").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(InputError):
        read_pcd(tmp_path / "cut.pcd")
    (tmp_path / "nohead.pcd").write_bytes(b"VERSION 0.7\nFIELDS x\n")
    with pytest.raises(InputError, match="expected a PCD header ending in a DATA line"):
        read_pcd(tmp_path / "nohead.pcd")


def test_depth_png_round_trip_and_scale(tmp_path):
    depth = np.array([[0.0, 1.234], [65.535, np.nan]], np.float32)
    path = write_depth_png(tmp_path / "d.png", depth, depth_scale_m=0.001)
    back = read_depth_png(path, 0.001)
    np.testing.assert_allclose(back[0, 1], 1.234, atol=1e-6)
    np.testing.assert_allclose(back[1, 0], 65.535, atol=1e-4)
    assert np.isnan(back[0, 0]) and np.isnan(back[1, 1])
    assert np.isnan(read_depth_png(path, 0.001, max_valid_raw=65534)[1, 0])
    with pytest.raises(InputError, match="expected values up to"):
        write_depth_png(tmp_path / "far.png", np.array([[70.0]]), 0.001)


def test_real_esanet_depth_in_tenths_of_mm():
    depth = read_depth_png(DATA / "esanet" / "sample_depth.png", 1e-4, max_valid_raw=65534)
    assert depth.shape == (424, 512)
    assert 2.3 < np.nanmedian(depth) < 2.6  # the README: median ≈ 2.45 m
    assert 0.05 < np.isnan(depth).mean() < 0.3


def test_load_frame_needs_intrinsics_for_depth_images(tmp_path):
    with pytest.raises(InputError, match="expected intrinsics"):
        load_frame(DATA / "esanet" / "sample_depth.png")
    with pytest.raises(InputError, match="expected a .pcd cloud or a 16-bit depth image"):
        load_frame(tmp_path / "x.txt")
    frame = load_frame(DATA / "mosd" / "test31.pcd")
    assert frame.rgb is not None and frame.size == (480, 640) and frame.name == "test31"
    with pytest.raises(InputError, match="expected a 16-bit single-channel depth PNG"):
        load_frame(DATA / "esanet" / "sample_rgb.png", intrinsics=frame_intrinsics())


def frame_intrinsics():
    from edgeseg.geometry.camera import Intrinsics

    return Intrinsics(365.5, 365.5, 255.5, 211.5, 512, 424)

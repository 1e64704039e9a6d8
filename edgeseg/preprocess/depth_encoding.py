"""Depth encodings of thesis § 4.1: H (height over ground), horizontal disparity, angle (HHA).

Float channels are in physical units (metres, disparity units, degrees); ``scale_to_uint8``
maps them linearly to 8 bit over configured ranges (H: [0, 5] m, disparity: [9, 60] with
B·f = 120, angle: [0, 180]°).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from edgeseg.config.schema import EncodingConfig
from edgeseg.errors import InputError, NoValidDepthError
from edgeseg.geometry.camera import check_points
from edgeseg.geometry.plane import GroundPlane
from edgeseg.preprocess.inpaint import HoleFiller, NoValidValuesError, inpaint_holes
from edgeseg.preprocess.normals import coarse_surface_angle_deg, upsample_grid
from edgeseg.preprocess.row_bands import run_in_row_bands, submit


@dataclass(frozen=True)
class EncodedDepth:
    """The encoded depth of one frame.

    values: float32 (H, W, C), physical units, holes filled (C = 1 for "h", 3 for "hha" in
        the order height m, disparity, angle °).
    image_u8: uint8 (H, W, C), the same mapped to 8 bit — what the network sees.
    valid: bool (H, W, C), True where the value was measured (False = inpainted).
    """

    values: np.ndarray
    image_u8: np.ndarray
    valid: np.ndarray


def points_to_disparity(points: np.ndarray, disparity_bf: float = 120.0,
                        out: np.ndarray | None = None) -> np.ndarray:
    """Horizontal disparity B·f / z of an emulated stereo rig (thesis eq. 4.2), float32 (H, W).

    out: optional float32 (H, W) array to write into (e.g. a row band of a larger image).
    """
    check_points(points)
    # z > 0 wherever there is a return; NaN (no return) stays NaN.
    return np.divide(np.float32(disparity_bf), points[..., 2], out=out)


def scale_to_uint8(values: np.ndarray, value_range: tuple[float, float]) -> np.ndarray:
    """Map float32 ``values`` linearly from [lo, hi] to [0, 255], rounding and clipping.

    NaN becomes 0 (thesis fig. 4.1: black = missing).
    """
    lo, hi = value_range
    if not hi > lo:
        raise InputError(f"expected a range lo < hi, got {list(value_range)}")
    values = np.asarray(values, np.float32)
    if np.isnan(values).any():
        values = values.copy()
        cv2.patchNaNs(values, float(lo))
    return _to_uint8(values, value_range)


def _to_uint8(values: np.ndarray, value_range: tuple[float, float],
              out: np.ndarray | None = None) -> np.ndarray:
    """``scale_to_uint8`` for NaN-free float32 input (the encoder's inpainted channels)."""
    lo, hi = value_range
    alpha = 255.0 / (hi - lo)
    # One saturating pass (round, clip to [0, 255]) instead of numpy's four.
    return cv2.addWeighted(values, alpha, values, 0.0, -lo * alpha, dst=out, dtype=cv2.CV_8U)


def encode_depth(points: np.ndarray, plane: GroundPlane, config: EncodingConfig,
                 parallel: bool = True) -> EncodedDepth:
    """Encode an organized cloud as H (``channels: h``) or HHA, inpainted, float and 8 bit.

    points: float32 (H, W, 3), camera frame, metres, NaN = no return.
    plane: the ground plane in the same camera frame.
    parallel: use a second core (numpy and OpenCV release the GIL). H: the full-frame passes
        run in two row bands on frames of ``row_bands.MIN_BAND_PIXELS`` pixels or more (on
        smaller ones the hand-offs cost more than the second band saves); HHA: the angle
        channel runs on a second thread while H and disparity are encoded (about 1.6x faster
        on 2 cores). False: everything on the calling thread. The result is the same either way.
    """
    check_points(points)
    if not isinstance(plane, GroundPlane):
        raise InputError(f"plane: expected a GroundPlane in the cloud's camera frame, got "
                         f"{type(plane).__name__}")
    if not isinstance(config, EncodingConfig):
        raise InputError(f"config: expected an EncodingConfig (profile.encoding), got "
                         f"{type(config).__name__}")
    if points.shape[0] * points.shape[1] == 0:
        raise InputError(f"expected a cloud with at least one valid point, got an empty cloud "
                         f"of shape {points.shape}")

    def height(band: np.ndarray, out: np.ndarray) -> None:
        plane.height_of(band, out=out)

    if config.channels == "h":
        return _encode_channel(points, height, config.height_range_m, config,
                               bands=None if parallel else 1)
    angle_args = (points, plane.normal, config)
    future = submit(_angle_channel, *angle_args) if parallel else None
    try:
        # With the angle on its own thread both cores are busy: H and D take one band each.
        h = _encode_channel(points, height, config.height_range_m, config, bands=1)
        def disparity(band: np.ndarray, out: np.ndarray) -> None:
            points_to_disparity(band, config.disparity_bf, out=out)

        d = _encode_channel(points, disparity, config.disparity_range, config, bands=1)
    except BaseException:
        if future is not None:
            future.exception()  # let the angle finish; this error (e.g. all NaN) is the cause
        raise
    angle = future.result() if future is not None else _angle_channel(*angle_args)
    filled_a, a_u8, holes_a = angle
    values = cv2.merge([h.values, d.values, filled_a])
    image_u8 = cv2.merge([h.image_u8, d.image_u8, a_u8])
    measured = h.valid.view(np.uint8)  # H and D: valid exactly where there is a return
    valid = cv2.merge([measured, measured, np.logical_not(holes_a).view(np.uint8)]).view(np.bool_)
    return EncodedDepth(values, image_u8, valid)


def _encode_channel(points: np.ndarray, write_band: Callable[[np.ndarray, np.ndarray], None],
                    value_range: tuple[float, float], config: EncodingConfig,
                    bands: int | None) -> EncodedDepth:
    """One channel computed from the cloud band by band, holes filled, 8 bit (C = 1).

    write_band(points[r0:r1], out) writes the channel's float32 values of those rows into
    ``out`` (NaN = no value). Each band's values go straight into the hole filler and are
    measured while in cache; after the inpainting, each band is filled and converted to 8 bit
    the same way. Bands run on both cores unless ``bands`` = 1.
    """
    filler = HoleFiller(points.shape[:2], config.inpaint_scale, config.inpaint_radius_px,
                        bands)
    image_u8 = np.empty(points.shape[:2], np.uint8)
    valid = np.empty(points.shape[:2], np.bool_)

    def measure(r0: int, r1: int) -> None:
        write_band(points[r0:r1], filler.values[r0:r1])
        filler.measure(r0, r1)

    def finish(r0: int, r1: int, fill: bool) -> None:
        if fill:
            filler.fill(r0, r1)
        _to_uint8(filler.values[r0:r1], value_range, out=image_u8[r0:r1])
        np.equal(filler.holes[r0:r1], 0, out=valid[r0:r1])

    run_in_row_bands(measure, filler.bands)
    try:
        fill = filler.inpaint()
    except NoValidValuesError:
        raise NoValidDepthError("expected a cloud with at least one valid point, got all NaN"
                                ) from None
    run_in_row_bands(lambda r0, r1: finish(r0, r1, fill), filler.bands)
    return EncodedDepth(filler.values[..., None], image_u8[..., None], valid[..., None])


def _angle_channel(points: np.ndarray, up: tuple[float, float, float], config: EncodingConfig
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The A channel: (inpainted angle °, its 8-bit image, its holes) — one worker's task.

    With ``normal_step_px`` > 1 the angle lives on a coarser grid anyway, so its holes are
    inpainted there (the inpainting still runs at 0.25x of the full image, same radius and
    method) before the one bilinear upsampling: a quarter of the full-resolution passes.
    Full-resolution holes are the upsampled coarse holes plus the pixels without a return.
    """
    step = config.normal_step_px
    bands = 1  # runs beside the H and D encoding: one core each
    no_return = np.isnan(points[..., 2])
    coarse = coarse_surface_angle_deg(points, np.asarray(up), config.normal_window_px,
                                      config.normal_max_depth_change, step)
    if np.isnan(coarse).all():
        raise NoValidDepthError(
            "expected a cloud where some surface normals can be estimated, got none (no "
            f"{config.normal_window_px}-pixel window has enough neighbouring returns); encode "
            "with channels: h, or fill the depth first")
    if step == 1:
        holes = np.isnan(coarse)
        holes |= no_return
        filled = inpaint_holes(coarse, config.inpaint_scale, config.inpaint_radius_px, holes=holes,
                               bands=bands)
    else:
        coarse_holes = np.isnan(coarse)
        filled_coarse = inpaint_holes(coarse, min(1.0, config.inpaint_scale * step),
                                      config.inpaint_radius_px, bands=bands)
        filled = upsample_grid(filled_coarse, no_return.shape, step)
        holes = upsample_grid(coarse_holes.view(np.uint8), no_return.shape, step,
                              cv2.INTER_NEAREST).view(np.bool_)
        holes |= no_return
    return filled, _to_uint8(filled, config.angle_range_deg), holes

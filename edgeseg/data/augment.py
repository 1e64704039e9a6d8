"""Thesis § 4.1 augmentations, each applied to RGB, the organized cloud and the labels together.

Geometric transforms move the *camera*, not just the image, so that height over ground
recomputed from the result by the shared preprocessing is still the height over the floor:

- mirroring = reflecting the world in the camera's y-z plane: x → -x for every point, the
  ground plane's normal n → (-n_x, n_y, n_z), principal point cx → W - 1 - cx;
- rotation by θ = rolling the camera about its optical axis: points and plane normal rotate
  by R_z(θ); for a pinhole camera this is exactly an affine map of the pixels about the
  principal point (also for fx ≠ fy);
- scaling by s = a longer focal length: fx, fy → s·fx, s·fy (points unchanged);
- cropping = moving the principal point (points unchanged).

All four are orthogonal in 3-D, so ``plane.height_of(point)`` is unchanged for every point:
the labels keep matching the geometry exactly (ground label ↔ height ≈ 0). They are composed
into one affine warp; points and labels are resampled with nearest neighbour (no invented
depths between a foreground and a background point), RGB bilinearly. Pixels brought in
from outside the image get no return (NaN) and the ignore label.

Content augmentations: colour/contrast jitter (RGB only); colour-shortcut breakers (grayscale,
blur, noise, JPEG artefacts, colour dropout: ``degrade_colour``, RGB only); cut-and-paste of objects from
other frames, preferring under-represented classes — pasted points are put on the target's
rays at the height they had over the donor's floor, and only where they are in front of
what the target saw; replacing "void" pixels' colours with another image; generated floor
markers (random codes like "Q63") drawn in perspective on the floor plane, over ground
pixels only, their points unchanged (a marker is paint on the floor).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from edgeseg.config.data import AugmentConfig
from edgeseg.data.markers import draw_marker_paint, random_marker_code
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics, rays_at
from edgeseg.geometry.plane import GroundPlane


def _require(frame: Frame, what: str) -> tuple[Intrinsics, GroundPlane]:
    if frame.intrinsics is None or frame.ground_plane is None or frame.rgb is None \
            or frame.labels is None:
        raise InputError(f"{frame.name}: {what}: expected a frame with rgb, labels, intrinsics "
                         "and a ground plane, got one without")
    return frame.intrinsics, frame.ground_plane


def warp_frame(frame: Frame, *, mirror: bool = False, scale: float = 1.0, angle_deg: float = 0.0,
               out_size: tuple[int, int] | None = None, offset_px: tuple[float, float] = (0.0, 0.0),
               ignore_index: int = 255) -> Frame:
    """Mirror, zoom by ``scale``, roll by ``angle_deg`` and crop to ``out_size`` (w, h).

    The input principal point lands at (s·cx - ox, s·cy - oy) in the output (after
    mirroring), with ``offset_px`` = (ox, oy) the crop window's corner in the scaled image.
    Returns a new frame whose points, plane and intrinsics describe the moved camera.
    """
    k, plane = _require(frame, "warp")
    h, w = frame.size
    ow, oh = out_size if out_size is not None else (w, h)
    cx, cy = k.cx, k.cy
    flip = -1.0 if mirror else 1.0
    if mirror:
        cx = w - 1 - cx
    theta = math.radians(angle_deg)
    c, s = math.cos(theta), math.sin(theta)
    # Normalised image coordinates rotate like the points: (x/z, y/z) → R2(θ) (x/z, y/z).
    f = np.diag([k.fx, k.fy])
    lin = scale * f @ np.array([[c, -s], [s, c]]) @ np.linalg.inv(f) @ np.diag([flip, 1.0])
    new_c = np.array([scale * cx - offset_px[0], scale * cy - offset_px[1]])
    src_c = np.array([k.cx, k.cy])
    matrix = np.concatenate([lin, (new_c - lin @ src_c)[:, None]], axis=1)
    border = cv2.BORDER_CONSTANT
    rgb = cv2.warpAffine(frame.rgb, matrix, (ow, oh), flags=cv2.INTER_LINEAR, borderMode=border,
                         borderValue=(0, 0, 0))
    labels = cv2.warpAffine(frame.labels, matrix, (ow, oh), flags=cv2.INTER_NEAREST,
                            borderMode=border, borderValue=ignore_index)
    points = cv2.warpAffine(frame.points, matrix, (ow, oh), flags=cv2.INTER_NEAREST,
                            borderMode=border, borderValue=(float("nan"),) * 4)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([flip, 1.0, 1.0])
    points = cv2.transform(points, rotation.astype(np.float32))
    normal = rotation @ np.asarray(plane.normal)
    intrinsics = Intrinsics(k.fx * scale, k.fy * scale, float(new_c[0]), float(new_c[1]), ow, oh)
    return Frame(points=np.ascontiguousarray(points, np.float32), rgb=rgb, labels=labels,
                 intrinsics=intrinsics,
                 ground_plane=GroundPlane(tuple(float(v) for v in normal), plane.offset_m),
                 timestamp_s=frame.timestamp_s, name=frame.name)


def jitter_colour(rgb: np.ndarray, rng: np.random.Generator, *, brightness: float,
                  contrast: float, saturation: float, hue_deg: float) -> np.ndarray:
    """Random brightness (±), contrast (±, about the mean), saturation (±) and hue (±°)."""
    # In place, one float32 buffer: the same operations per element as (x - m) * c + m and
    # g + (x - g) * s, so the same values, without a temporary array per operation.
    image = rgb.astype(np.float32)
    image *= np.float32(1.0 + rng.uniform(-brightness, brightness))
    mean = image.mean()
    image -= mean
    image *= np.float32(1.0 + rng.uniform(-contrast, contrast))
    image += mean
    grey = (image @ np.array([0.299, 0.587, 0.114], np.float32))[..., None]
    sat = np.float32(1.0 + rng.uniform(-saturation, saturation))
    image -= grey
    image *= sat
    image += grey
    image += np.float32(0.5)
    out = np.clip(image, 0, 255, out=image).astype(np.uint8)
    shift = rng.uniform(-hue_deg, hue_deg)
    if abs(shift) >= 1.0:
        hsv = cv2.cvtColor(out, cv2.COLOR_RGB2HSV)  # H in [0, 180): 2° per unit
        hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + int(round(shift / 2))) % 180).astype(np.uint8)
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return out


def degrade_colour(rgb: np.ndarray, rng: np.random.Generator, config: AugmentConfig
                   ) -> np.ndarray:
    """Colour-shortcut breakers on uint8 RGB (H, W, 3) → uint8 RGB of the same size.

    Each step runs with its own probability from ``config`` (grayscale, Gaussian blur,
    Gaussian noise, JPEG re-encoding, colour dropout to the mean colour), in that order; a
    step whose probability is 0 draws no random numbers. Labels and points are untouched:
    nothing here moves a pixel.
    """
    out = rgb
    if config.grayscale_probability > 0 and rng.random() < config.grayscale_probability:
        grey = cv2.cvtColor(out, cv2.COLOR_RGB2GRAY)
        out = np.repeat(grey[..., None], 3, axis=2)
    if config.blur_probability > 0 and rng.random() < config.blur_probability:
        sigma = float(rng.uniform(*config.blur_sigma_px))
        if sigma > 0.05:
            out = cv2.GaussianBlur(out, (0, 0), sigma)
    if config.noise_probability > 0 and rng.random() < config.noise_probability:
        sigma = float(rng.uniform(*config.noise_sigma))
        noisy = rng.normal(0.0, sigma, out.shape).astype(np.float32)
        noisy += out  # in place: the sum of the two float32 values, as out + noise
        noisy += np.float32(0.5)
        out = np.clip(noisy, 0, 255, out=noisy).astype(np.uint8)
    if config.jpeg_probability > 0 and rng.random() < config.jpeg_probability:
        quality = int(rng.integers(config.jpeg_quality[0], config.jpeg_quality[1] + 1))
        ok, data = cv2.imencode(".jpg", np.ascontiguousarray(out[..., ::-1]),
                                [cv2.IMWRITE_JPEG_QUALITY, quality])
        if ok:
            out = np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])
    if config.colour_dropout_probability > 0 and rng.random() < config.colour_dropout_probability:
        mean = out.reshape(-1, 3).mean(axis=0)
        out = np.broadcast_to(np.round(mean).astype(np.uint8), out.shape).copy()
    return np.ascontiguousarray(out)


def paste_object(frame: Frame, donor: Frame, pixels: tuple[np.ndarray, np.ndarray],
                 class_id: int) -> Frame:
    """Paste the ``pixels`` (ys, xs: integer arrays of row and column indices, one
    ``object_pixels`` region) of ``donor`` (same size) into ``frame`` as class ``class_id``.

    Each pasted point keeps its height over the donor's floor and moves along the target
    pixel's ray to that height over the target's floor (so a pasted person stands on the
    target's floor); pixels where the target already sees something nearer stay the
    target's (occlusion); pasted pixels without a valid point become no-return.
    """
    k, plane = _require(frame, "cut-and-paste")
    _, donor_plane = _require(donor, "cut-and-paste donor")
    if donor.size != frame.size:
        raise InputError(f"cut-and-paste: expected a donor of size {frame.size}, got {donor.size}")
    # Only the object's pixels (a few percent of the frame) are computed: a training crop
    # pastes one to three objects, and whole-frame rays and heights were most of its time.
    ys, xs = pixels
    height = donor_plane.height_of(donor.points[ys, xs][:, None, :])[:, 0]
    rays = rays_at(k, xs, ys)
    n = np.asarray(plane.normal, np.float32)
    denom = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (height - np.float32(plane.offset_m)) / denom
    has_point = np.isfinite(z) & (z > 0.05) & (np.abs(denom) > 1e-3)
    target_z = frame.points[ys, xs, 2]
    paste = ~np.isfinite(target_z) | ~has_point | (z < target_z)  # in front of the target
    ys, xs = ys[paste], xs[paste]
    points = frame.points.copy()
    points[ys, xs] = np.where(has_point[paste][:, None], rays[paste] * z[paste][:, None], np.nan)
    rgb = frame.rgb.copy()
    rgb[ys, xs] = donor.rgb[ys, xs]
    labels = frame.labels.copy()
    labels[ys, xs] = class_id
    return replace(frame, points=points, rgb=rgb, labels=labels)


def replace_void(frame: Frame, background: np.ndarray, void_index: int) -> Frame:
    """The RGB of every ``void`` pixel taken from ``background`` (resized to fit); depth and
    labels unchanged (void stays void: thesis § 4.1 used VOC images for this)."""
    if frame.rgb is None or frame.labels is None:
        raise InputError(f"{frame.name}: void replacement: expected rgb and labels, got none")
    h, w = frame.size
    if background.shape[:2] != (h, w):
        background = cv2.resize(background, (w, h), interpolation=cv2.INTER_LINEAR)
    void = frame.labels == void_index
    rgb = frame.rgb.copy()
    rgb[void] = background[void]
    return replace(frame, rgb=rgb)


def random_background(rng: np.random.Generator, height: int, width: int,
                      where: np.ndarray | None = None) -> np.ndarray:
    """A varied uint8 RGB image (gradients, stripes, blobs, noise) standing in for the
    thesis's unlabelled VOC images as void content.

    where: (height, width) bool, the pixels the caller will read (void replacement reads the
    void pixels only). The others are left 0, but every random number of the whole image is
    still drawn, so ``rng`` ends in the same state and the ``where`` pixels have the values
    of the whole image, bit for bit.
    """
    # The draws first, in the order of the whole-image version: three stripe patterns, then
    # the shapes, then the noise's sigma (the pixel arithmetic draws nothing).
    size = max(height, width)
    stripes = []
    for _ in range(3):
        a, b = rng.uniform(-1, 1, 2) / size
        base, amplitude = rng.uniform(40, 200), rng.uniform(20, 80)
        stripes.append((a, b, base, amplitude, rng.uniform(1, 12), rng.uniform(0, 6.3)))
    shapes = []
    for _ in range(int(rng.integers(3, 12))):
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        radius = int(rng.integers(max(2, width // 40), max(3, width // 6)))
        colour = tuple(float(c) for c in rng.uniform(0, 255, 3))
        shapes.append((centre, radius, colour, bool(rng.random() < 0.5)))
    sigma = rng.uniform(2, 15)
    # The stripes are computed where the caller reads only: the shapes overwrite their pixels
    # without reading them (OpenCV anti-aliases on 8-bit images only; on this float32 image
    # LINE_AA draws like LINE_8), so no pixel outside ``where`` can reach one inside.
    ys, xs = np.nonzero(np.ones((height, width), bool) if where is None else where)
    yy, xx = ys.astype(np.float32), xs.astype(np.float32)
    image = np.zeros((height, width, 3), np.float32)
    for ch, (a, b, base, amplitude, frequency, phase) in enumerate(stripes):
        image[ys, xs, ch] = base + amplitude * np.sin(2 * np.pi * (a * xx + b * yy) * frequency
                                                      + phase)
    for centre, radius, colour, circle in shapes:
        if circle:
            cv2.circle(image, centre, radius, colour, -1, cv2.LINE_AA)
        else:
            cv2.rectangle(image, centre, (centre[0] + radius, centre[1] + radius // 2), colour, -1)
    noise = rng.normal(0, sigma, image.shape).astype(np.float32)
    if where is None:
        image += noise
        return np.clip(image, 0, 255).astype(np.uint8)
    out = np.zeros((height, width, 3), np.uint8)
    out[where] = np.clip(image[where] + noise[where], 0, 255).astype(np.uint8)
    return out


def paste_marker(frame: Frame, rng: np.random.Generator, *, size_m: float, ground_index: int,
                 marker_index: int, max_distance_m: float = 6.0) -> Frame:
    """Draw a generated marker (random code) on the floor plane in perspective.

    The square lies on the frame's ground plane around a random visible ground pixel, at a
    random rotation, projected with the frame's intrinsics; its paint gets a random
    brightness. Only ground pixels change (objects in front occlude it); points unchanged.
    Returns the frame unchanged when no suitable ground pixel is found.
    """
    k, plane = _require(frame, "marker")
    z = frame.points[..., 2]
    candidates = np.flatnonzero((frame.labels == ground_index).reshape(-1)
                                & (z.reshape(-1) < max_distance_m))
    if candidates.size == 0:
        return frame
    p0 = frame.points.reshape(-1, 3)[int(rng.choice(candidates))].astype(np.float64)
    n = np.asarray(plane.normal, np.float64)
    p0 = p0 - (n @ p0 + plane.offset_m) * n  # exactly on the plane
    e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    yaw = rng.uniform(0, 2 * np.pi)
    a, b = math.cos(yaw) * e1 + math.sin(yaw) * e2, -math.sin(yaw) * e1 + math.cos(yaw) * e2
    half = size_m / 2
    corners3 = np.array([p0 - half * a - half * b, p0 + half * a - half * b,
                         p0 + half * a + half * b, p0 - half * a + half * b])
    if (corners3[:, 2] <= 0.1).any():
        return frame
    corners = np.stack([k.fx * corners3[:, 0] / corners3[:, 2] + k.cx,
                        k.fy * corners3[:, 1] / corners3[:, 2] + k.cy], axis=1).astype(np.float32)
    px = 128
    paint = draw_marker_paint(random_marker_code(rng), px, filled=bool(rng.random() < 0.3),
                              line_fraction=float(rng.uniform(0.06, 0.12)))
    square = np.float32([[0, 0], [px - 1, 0], [px - 1, px - 1], [0, px - 1]])
    homography = cv2.getPerspectiveTransform(square, corners)
    h, w = frame.size
    paint_img = cv2.warpPerspective(paint, homography, (w, h), flags=cv2.INTER_LINEAR)
    cover = cv2.warpPerspective(np.ones((px, px), np.float32), homography, (w, h),
                                flags=cv2.INTER_LINEAR)
    # Outside the square's bounding box (plus the 1-pixel reach of bilinear sampling) both
    # warps are 0, so only that window is blended (a far marker covers a few hundred pixels).
    x0, y0 = (max(0, int(math.floor(v)) - 1) for v in corners.min(axis=0))
    x1 = min(w, max(0, int(math.ceil(corners[:, 0].max())) + 2))
    y1 = min(h, max(0, int(math.ceil(corners[:, 1].max())) + 2))
    window = np.s_[y0:y1, x0:x1]
    ground = frame.labels[window] == ground_index
    region = (cover[window] > 0.5) & ground
    if not region.any():
        return frame
    brightness = float(rng.uniform(0.55, 1.0))
    tint = rng.uniform(0.93, 1.0, 3).astype(np.float32)
    paint_rgb = np.float32(255.0 * brightness) * tint
    alpha = (paint_img[window] * ground)[..., None]
    blended = frame.rgb[window].astype(np.float32) * (1 - alpha) + paint_rgb[None, None, :] * alpha
    rgb = frame.rgb.copy()
    rgb[window] = np.clip(blended + 0.5, 0, 255).astype(np.uint8)
    labels = frame.labels.copy()
    labels[window][region] = marker_index
    return replace(frame, rgb=rgb, labels=labels)


def object_pixels(labels: np.ndarray, class_id: int, min_pixels: int = 64
                  ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Connected regions (8-connected) of ``class_id`` in ``labels`` (H, W) with at least
    ``min_pixels`` pixels: (ys, xs) int32 index arrays each, in raster order (the order of
    ``np.nonzero(region_mask)``), regions in OpenCV's label order."""
    count, components, stats, _ = cv2.connectedComponentsWithStats(
        (labels == class_id).astype(np.uint8), connectivity=8)
    keep = [i for i in range(1, count) if stats[i, cv2.CC_STAT_AREA] >= min_pixels]
    if not keep:
        return []
    # One pass for all regions instead of one whole-frame comparison each: the labelled pixels
    # in raster order, grouped by region with a stable sort (raster order kept within one).
    flat = components.reshape(-1)
    inside = np.flatnonzero(flat).astype(np.int32)
    region = flat[inside]
    order = np.argsort(region, kind="stable")
    inside, region = inside[order], region[order]
    starts = np.searchsorted(region, keep)
    width = np.int32(labels.shape[1])
    return [divmod(inside[start:start + stats[i, cv2.CC_STAT_AREA]], width)
            for i, start in zip(keep, starts)]


@dataclass
class DonorPool:
    """Frames to cut objects (and void backgrounds) from.

    load: index → Frame with intrinsics and ground plane (the Dataset fits planes first);
    class_pixels: (F, C) per-frame class pixel counts (from the reader).
    keep_objects: remember each (frame, class)'s ``object_pixels`` after the first call (on
    when the frames themselves are cached: then they never change).
    """

    load: Callable[[int], Frame]
    class_pixels: np.ndarray
    keep_objects: bool = False
    _objects: dict[tuple[int, int, int], list[tuple[np.ndarray, np.ndarray]]] = field(
        default_factory=dict, repr=False)

    def objects(self, index: int, class_id: int, min_pixels: int = 64
                ) -> list[tuple[np.ndarray, np.ndarray]]:
        """``object_pixels`` of donor frame ``index`` for ``class_id``."""
        key = (index, class_id, min_pixels)
        found = self._objects.get(key)
        if found is None:
            found = object_pixels(self.load(index).labels, class_id, min_pixels)
            if self.keep_objects:
                self._objects[key] = found
        return found

    def set_keep_objects(self, keep: bool) -> None:
        """Turn ``keep_objects`` on or off (off forgets what was kept)."""
        self.keep_objects = keep
        if not keep:
            self._objects.clear()

    def class_weights(self, classes: Sequence[int], power: float) -> np.ndarray:
        """Probability of pasting each of ``classes``: ∝ (1 / frequency)^power (0 if absent)."""
        totals = self.class_pixels.sum(axis=0).astype(np.float64)
        freq = totals[list(classes)] / max(totals.sum(), 1.0)
        weights = np.where(freq > 0, np.power(np.where(freq > 0, freq, 1.0), -power), 0.0)
        return weights / weights.sum() if weights.sum() > 0 else weights

    def frame_with(self, class_id: int, rng: np.random.Generator, min_pixels: int = 200
                   ) -> int | None:
        """A random frame index holding at least ``min_pixels`` of ``class_id``."""
        holders = np.flatnonzero(self.class_pixels[:, class_id] >= min_pixels)
        return int(rng.choice(holders)) if holders.size else None


class FrameAugmenter:
    """Applies the profile's ``augment`` section to frames (one random draw per call).

    Order: content (cut-and-paste, void replacement, markers) on the original camera, then
    the geometric warp (mirror, scale, crop, rotation), then colour jitter, then
    ``degrade_colour``.
    """

    def __init__(self, config: AugmentConfig, *, class_names: Sequence[str],
                 ignore_index: int = 255, donors: DonorPool | None = None) -> None:
        self.config = config
        self.class_names = list(class_names)
        self.ignore_index = ignore_index
        self.donors = donors
        index = {name: i for i, name in enumerate(self.class_names)}
        self.ground = index.get("ground")
        self.void = index.get("void")
        self.marker = index.get("marker")
        unknown = [c for c in config.cut_paste_classes if c not in index]
        if unknown:
            raise InputError(f"augment.cut_paste_classes: expected names from {self.class_names}, "
                             f"got {unknown}")
        self.paste_classes = [index[c] for c in config.cut_paste_classes]

    def __call__(self, frame: Frame, rng: np.random.Generator,
                 out_size: tuple[int, int] | None = None) -> Frame:
        """An augmented copy of ``frame``, ``out_size`` (w, h) pixels (None: ``crop_size``
        of the config, or the frame's own size): the warp lands straight in that window."""
        cfg = self.config
        if not cfg.enabled:
            return frame
        if self.donors is not None and self.paste_classes and rng.random() < cfg.cut_paste_probability:
            weights = self.donors.class_weights(self.paste_classes, cfg.cut_paste_power)
            for _ in range(int(rng.integers(1, cfg.cut_paste_max_objects + 1))):
                if weights.sum() <= 0:
                    break
                class_id = self.paste_classes[int(rng.choice(len(weights), p=weights))]
                donor_index = self.donors.frame_with(class_id, rng)
                if donor_index is None:
                    continue
                donor = self.donors.load(donor_index)
                if donor.size != frame.size:
                    continue
                objects = self.donors.objects(donor_index, class_id)
                if objects:
                    frame = paste_object(frame, donor, objects[int(rng.integers(len(objects)))],
                                         class_id)
        if self.void is not None and rng.random() < cfg.void_replace_probability:
            if self.donors is not None and rng.random() < 0.5:
                background = self.donors.load(int(rng.integers(len(self.donors.class_pixels)))).rgb
            else:
                background = random_background(rng, *frame.size,
                                               where=frame.labels == self.void)
            frame = replace_void(frame, background, self.void)
        if self.ground is not None and self.marker is not None and rng.random() < cfg.marker_probability:
            for _ in range(int(rng.integers(1, cfg.marker_max_count + 1))):
                frame = paste_marker(frame, rng, size_m=float(rng.uniform(*cfg.marker_size_m)),
                                     ground_index=self.ground, marker_index=self.marker)
        h, w = frame.size
        out_w, out_h = (out_size if out_size is not None
                        else cfg.crop_size if cfg.crop_size is not None else (w, h))
        scale = float(math.exp(rng.uniform(math.log(cfg.scale_range[0]),
                                           math.log(cfg.scale_range[1]))))
        # The crop window's corner in the scaled image: anywhere it fits (or centred-ish
        # with padding when the scaled image is smaller than the output).
        ox = rng.uniform(min(0.0, scale * w - out_w), max(0.0, scale * w - out_w))
        oy = rng.uniform(min(0.0, scale * h - out_h), max(0.0, scale * h - out_h))
        frame = warp_frame(frame, mirror=bool(rng.random() < cfg.mirror_probability), scale=scale,
                           angle_deg=float(rng.uniform(-cfg.rotation_deg, cfg.rotation_deg)),
                           out_size=(out_w, out_h), offset_px=(ox, oy),
                           ignore_index=self.ignore_index)
        rgb = jitter_colour(frame.rgb, rng, brightness=cfg.brightness, contrast=cfg.contrast,
                            saturation=cfg.saturation, hue_deg=cfg.hue_deg)
        return replace(frame, rgb=degrade_colour(rgb, rng, cfg))

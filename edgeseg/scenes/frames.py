"""Synthetic warehouse-like RGB frames with labels and FCN-like unaries (CRF tests, benchmarks).

Not the training-data generator (that renders 3-D warehouses with Open3D); this draws a
camera-like 2-D picture of a warehouse aisle — floor with perspective shading and markers,
racks and walls (void), pallets with slats, people, forklifts with masts and thin forks —
with lens blur and sensor noise, so colour edges coincide with label edges as in a real
frame. The unaries imitate an FCN-8s output: per-class logits from the label map, pooled to
stride 8, blurred, perturbed with smooth noise and confusion blobs, upsampled bilinearly, so
boundaries are coarse and blobby and thin parts are missed.

Class indices follow the default profile: 0 ground, 1 pallet, 2 person, 3 forklift,
4 marker, 5 void.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edgeseg.errors import InputError

GROUND, PALLET, PERSON, FORKLIFT, MARKER, VOID = range(6)
NUM_CLASSES = 6


@dataclass(frozen=True)
class SyntheticFrame:
    """rgb uint8 (H, W, 3); labels uint8 (H, W) in 0..5; unary_logits float32 (6, H, W)."""

    rgb: np.ndarray
    labels: np.ndarray
    unary_logits: np.ndarray
    name: str


def _color(rng: np.random.Generator, base: tuple[int, int, int], spread: float) -> tuple[int, ...]:
    value = np.clip(np.asarray(base, np.float64) + rng.normal(0.0, spread, 3), 0, 255)
    return tuple(int(v) for v in value)


def _paint(rgb: np.ndarray, labels: np.ndarray, mask: np.ndarray, color: tuple[int, ...],
           label: int) -> None:
    rgb[mask] = color
    labels[mask] = label


def _poly_mask(shape: tuple[int, int], points: np.ndarray) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(points).astype(np.int32)], 1)
    return mask.astype(bool)


def _rect_mask(shape: tuple[int, int], x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    mask = np.zeros(shape, bool)
    h, w = shape
    ya, yb = int(np.clip(round(y0), 0, h)), int(np.clip(round(y1), 0, h))
    xa, xb = int(np.clip(round(x0), 0, w)), int(np.clip(round(x1), 0, w))
    mask[ya:yb, xa:xb] = True
    return mask


def _draw_background(rgb: np.ndarray, labels: np.ndarray, horizon: int,
                     rng: np.random.Generator) -> None:
    h, w = labels.shape
    rows = np.arange(h, dtype=np.float32)[:, None]
    wall = np.asarray(_color(rng, (150, 150, 140), 15), np.float32)
    rgb[:horizon] = np.clip(wall * (0.75 + 0.25 * rows[:horizon] / max(horizon, 1)), 0, 255)[:, None]
    labels[:horizon] = VOID
    # racks: tall dark-blue uprights with orange beams and boxes on the shelves
    x = rng.uniform(-40, 60)
    upright, beam = _color(rng, (40, 60, 120), 10), _color(rng, (220, 110, 30), 15)
    while x < w:
        bay = rng.uniform(140, 240)
        for level in range(3):
            y = horizon * (0.15 + 0.3 * level) + rng.uniform(-5, 5)
            if rng.random() < 0.7:
                box = _color(rng, (170, 140, 100), 25)
                mask = _rect_mask((h, w), x + 12, y - rng.uniform(30, 60), x + bay - 12, y)
                _paint(rgb, labels, mask, box, VOID)
            _paint(rgb, labels, _rect_mask((h, w), x, y, x + bay, y + 8), beam, VOID)
        _paint(rgb, labels, _rect_mask((h, w), x, 0, x + 10, horizon), upright, VOID)
        x += bay
    floor = np.asarray(_color(rng, (120, 120, 118), 12), np.float32)
    shade = 0.7 + 0.45 * (rows[horizon:] - horizon) / max(h - horizon, 1)
    rgb[horizon:] = np.clip(floor * shade, 0, 255)[:, None]
    labels[horizon:] = GROUND
    # floor markers: painted lane lines in perspective and a few squares
    tape = _color(rng, (230, 200, 40), 15)
    for side in (-1, 1):
        x_far = w / 2 + side * rng.uniform(60, 160)
        x_near = w / 2 + side * rng.uniform(300, 520)
        width_far, width_near = 2.0, rng.uniform(9, 16)
        pts = np.array([[x_far - width_far, horizon + 4], [x_far + width_far, horizon + 4],
                        [x_near + width_near, h], [x_near - width_near, h]])
        _paint(rgb, labels, _poly_mask((h, w), pts), tape, MARKER)
    for _ in range(rng.integers(1, 4)):
        cx, cy = rng.uniform(0.1 * w, 0.9 * w), rng.uniform(horizon + 40, h - 20)
        size = 6 + 30 * (cy - horizon) / (h - horizon)
        _paint(rgb, labels, _rect_mask((h, w), cx - size, cy - size / 2, cx + size, cy + size / 2),
               _color(rng, (200, 40, 40), 20), MARKER)


def _draw_pallet(rgb: np.ndarray, labels: np.ndarray, x: float, y_base: float, scale: float,
                 rng: np.random.Generator) -> None:
    shape = labels.shape
    wood, dark = _color(rng, (165, 120, 75), 18), _color(rng, (60, 45, 30), 8)
    width, height = 220 * scale, 28 * scale
    top = y_base - height
    _paint(rgb, labels, _rect_mask(shape, x, top, x + width, y_base), wood, PALLET)
    # the gaps between the blocks are dark and show the floor behind: still "pallet" or not?
    # They are labelled as the background they reveal, as an annotator would.
    for k in range(2):
        gx = x + width * (0.12 + 0.46 * k)
        gap = _rect_mask(shape, gx + width * 0.1, top + height * 0.3, gx + width * 0.32, y_base)
        rgb[gap] = dark
        labels[gap] = GROUND
    if rng.random() < 0.7:  # a load on the pallet: shrink-wrapped boxes (void)
        load_h = rng.uniform(60, 140) * scale
        mask = _rect_mask(shape, x + 6 * scale, top - load_h, x + width - 6 * scale, top)
        _paint(rgb, labels, mask, _color(rng, (190, 170, 130), 25), VOID)


def _draw_person(rgb: np.ndarray, labels: np.ndarray, x: float, y_feet: float, scale: float,
                 rng: np.random.Generator) -> None:
    shape = labels.shape
    height = 330 * scale
    vest = _color(rng, (230, 220, 40) if rng.random() < 0.6 else (60, 70, 90), 20)
    trousers, skin = _color(rng, (40, 45, 60), 10), _color(rng, (200, 160, 130), 20)
    leg_w = 0.09 * height
    for dx in (-0.11, 0.02):
        pts = np.array([[x + dx * height, y_feet - 0.48 * height],
                        [x + dx * height + leg_w, y_feet - 0.48 * height],
                        [x + dx * height + leg_w + rng.uniform(-4, 4) * scale, y_feet],
                        [x + dx * height + rng.uniform(-4, 4) * scale, y_feet]])
        _paint(rgb, labels, _poly_mask(shape, pts), trousers, PERSON)
    torso = np.array([[x - 0.14 * height, y_feet - 0.82 * height], [x + 0.14 * height,
                      y_feet - 0.82 * height], [x + 0.12 * height, y_feet - 0.46 * height],
                      [x - 0.13 * height, y_feet - 0.46 * height]])
    _paint(rgb, labels, _poly_mask(shape, torso), vest, PERSON)
    for side in (-1, 1):  # arms
        pts = np.array([[x + side * 0.14 * height, y_feet - 0.80 * height],
                        [x + side * 0.19 * height, y_feet - 0.78 * height],
                        [x + side * 0.21 * height, y_feet - 0.52 * height],
                        [x + side * 0.17 * height, y_feet - 0.52 * height]])
        _paint(rgb, labels, _poly_mask(shape, pts), vest, PERSON)
    head = np.zeros(shape, np.uint8)
    cv2.ellipse(head, (int(x), int(y_feet - 0.9 * height)),
                (int(0.06 * height), int(0.075 * height)), 0, 0, 360, 1, -1)
    _paint(rgb, labels, head.astype(bool), skin, PERSON)


def _draw_forklift(rgb: np.ndarray, labels: np.ndarray, x: float, y_base: float, scale: float,
                   rng: np.random.Generator) -> None:
    shape = labels.shape
    body = _color(rng, (235, 150, 20) if rng.random() < 0.6 else (220, 200, 30), 15)
    dark, steel = _color(rng, (35, 35, 35), 5), _color(rng, (90, 90, 95), 8)
    facing = 1 if rng.random() < 0.5 else -1
    w_body, h_body = 240 * scale, 150 * scale
    x0 = x if facing == 1 else x - w_body
    _paint(rgb, labels, _rect_mask(shape, x0, y_base - h_body - 30 * scale, x0 + w_body,
                                   y_base - 30 * scale), body, FORKLIFT)
    # overhead guard: thin posts and roof
    cab = np.array([[x0 + 0.2 * w_body, y_base - h_body - 30 * scale],
                    [x0 + 0.25 * w_body, y_base - 2.2 * h_body],
                    [x0 + 0.75 * w_body, y_base - 2.2 * h_body],
                    [x0 + 0.8 * w_body, y_base - h_body - 30 * scale]])
    outline = np.zeros(shape, np.uint8)
    cv2.polylines(outline, [np.round(cab).astype(np.int32)], False, 1, max(2, int(7 * scale)))
    _paint(rgb, labels, outline.astype(bool), dark, FORKLIFT)
    for wx in (0.2, 0.8):  # wheels
        wheel = np.zeros(shape, np.uint8)
        cv2.circle(wheel, (int(x0 + wx * w_body), int(y_base - 28 * scale)), int(30 * scale), 1, -1)
        _paint(rgb, labels, wheel.astype(bool), dark, FORKLIFT)
    mast_x = x0 + w_body if facing == 1 else x0 - 18 * scale
    _paint(rgb, labels, _rect_mask(shape, mast_x, y_base - 2.6 * h_body, mast_x + 18 * scale,
                                   y_base), steel, FORKLIFT)
    fork_y = y_base - rng.uniform(8, 60) * scale
    fx0 = mast_x if facing == 1 else mast_x - 150 * scale
    _paint(rgb, labels, _rect_mask(shape, fx0, fork_y - 6 * scale, fx0 + 168 * scale, fork_y),
           steel, FORKLIFT)


DESIGN_SIZE = (960, 540)  # the scene is laid out at this size, then resized


def draw_aisle_frame(*, width: int = 960, height: int = 540, seed: int = 0,
                 noise_sigma: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Draw one warehouse-like frame: (rgb uint8 (H, W, 3), labels uint8 (H, W)).

    The scene is drawn at 960x540 and resized (area for colour, nearest for labels), so
    every size shows the same scene; sensor noise is added at the output size.
    """
    if width < 8 or height < 8:
        raise InputError(f"expected a frame of at least 8x8 pixels, got {width}x{height}")
    rng = np.random.default_rng(seed)
    width_out, height_out = width, height
    width, height = DESIGN_SIZE
    rgb = np.zeros((height, width, 3), np.uint8)
    labels = np.zeros((height, width), np.uint8)
    horizon = int(height * rng.uniform(0.35, 0.5))
    _draw_background(rgb, labels, horizon, rng)
    objects = []
    for _ in range(rng.integers(3, 7)):
        y = rng.uniform(horizon + 0.1 * (height - horizon), height * 1.02)
        scale = 0.25 + 1.1 * (y - horizon) / (height - horizon)
        objects.append((y, rng.uniform(-0.05, 0.95) * width, scale,
                        rng.choice([PALLET, PERSON, FORKLIFT], p=[0.45, 0.3, 0.25])))
    shade = np.ones((height, width), np.float32)
    for y, x, scale, kind in sorted(objects):  # far objects first: near ones occlude them
        # a soft contact shadow on the floor: a colour edge that is no label edge
        shadow = np.zeros((height, width), np.float32)
        cv2.ellipse(shadow, (int(x + 110 * scale), int(y)), (int(150 * scale), int(14 * scale) + 1),
                    0, 0, 360, 1.0, -1)
        shade *= 1.0 - 0.35 * cv2.GaussianBlur(shadow, (0, 0), 1 + 6 * scale)
        draw = {PALLET: _draw_pallet, PERSON: _draw_person, FORKLIFT: _draw_forklift}[kind]
        draw(rgb, labels, x, y, scale, rng)
    # surface texture (dirt, grain), illumination falloff, lens blur, sensor noise
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float32)
    vignette = 1.0 - 0.35 * (((cols - width / 2) / width) ** 2 + ((rows - height / 2) / height) ** 2)
    texture = np.ones((height, width), np.float32)
    for cell_px, amplitude in ((48, 0.10), (12, 0.06), (3, 0.04)):
        field = rng.normal(0.0, 1.0, (max(2, height // cell_px), max(2, width // cell_px)))
        texture += amplitude * cv2.resize(field.astype(np.float32), (width, height),
                                          interpolation=cv2.INTER_CUBIC)
    texture[labels == VOID] = 1.0 + 0.5 * (texture[labels == VOID] - 1.0)
    image = rgb.astype(np.float32) * (vignette * texture * shade)[..., None]
    image = cv2.GaussianBlur(image, (0, 0), 0.8)
    if (width_out, height_out) != DESIGN_SIZE:
        image = cv2.resize(image, (width_out, height_out), interpolation=cv2.INTER_AREA)
        labels = cv2.resize(labels, (width_out, height_out), interpolation=cv2.INTER_NEAREST)
    image += rng.normal(0.0, noise_sigma, image.shape).astype(np.float32)
    return np.clip(image, 0, 255).astype(np.uint8), labels


def fcn_like_unaries(labels: np.ndarray, *, seed: int = 0, stride: int = 8,
                     confidence: float = 5.0, noise: float = 0.9,
                     num_classes: int = NUM_CLASSES) -> np.ndarray:
    """Per-class logits float32 (C, H, W) that look like an FCN-8s output for ``labels``.

    One-hot labels are area-pooled to ``stride``, blurred by one coarse cell, perturbed by
    smooth per-class noise (amplitude ``noise``) and a few confusion blobs that favour a wrong
    class, scaled by ``confidence`` and upsampled bilinearly: boundaries come out coarse and
    blobby, thin structures (forks, lane lines, posts) are weakened or lost.
    """
    rng = np.random.default_rng(seed + 7919)
    h, w = labels.shape
    hc, wc = max(1, -(-h // stride)), max(1, -(-w // stride))
    onehot = (labels[None] == np.arange(num_classes)[:, None, None]).astype(np.float32)
    coarse = np.stack([cv2.resize(c, (wc, hc), interpolation=cv2.INTER_AREA) for c in onehot])
    coarse = np.stack([cv2.GaussianBlur(c, (0, 0), 1.0) for c in coarse])
    smooth = rng.normal(0.0, 1.0, (num_classes, max(2, hc // 4), max(2, wc // 4))).astype(np.float32)
    smooth = np.stack([cv2.resize(c, (wc, hc), interpolation=cv2.INTER_CUBIC) for c in smooth])
    logits = confidence * (coarse + noise * 0.25 * smooth)
    for _ in range(int(rng.integers(3, 7))):  # confusion blobs: a wrong class wins locally
        cy, cx = rng.uniform(0, hc), rng.uniform(0, wc)
        radius = rng.uniform(1.0, 3.5)
        yy, xx = np.mgrid[0:hc, 0:wc]
        blob = np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * radius**2)).astype(np.float32)
        logits[int(rng.integers(0, num_classes))] += confidence * 0.8 * blob
    full = np.stack([cv2.resize(c, (w, h), interpolation=cv2.INTER_LINEAR) for c in logits])
    return np.ascontiguousarray(full, dtype=np.float32)


def synthetic_frames(*, count: int = 8, width: int = 960, height: int = 540,
                     seed: int = 0) -> list[SyntheticFrame]:
    """A fixed, seeded set of ``count`` frames with FCN-like unaries."""
    frames = []
    for k in range(count):
        rgb, labels = draw_aisle_frame(width=width, height=height, seed=seed + k)
        unary = fcn_like_unaries(labels, seed=seed + k, stride=max(2, round(8 * width / 960)))
        frames.append(SyntheticFrame(rgb, labels, unary, f"synthetic_{seed + k:03d}"))
    return frames

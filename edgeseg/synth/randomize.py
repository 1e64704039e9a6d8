"""Domain randomisation of a built scene's colours and of its lights (``appearance``,
``lighting`` sections of the scene YAML).

The net should not learn the generator's palette: with the scene's ``appearance`` ranges every
object gets its own colour draw (hue rotation, saturation and value gain, or a uniformly random
colour), the lights their own colour temperatures. All draws come from the generator passed
in, so a scene stays a function of its seed.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from edgeseg.synth.geometry import SceneGeometry
from edgeseg.synth.objects import FORKLIFT, GROUND, MARKER, PALLET, PERSON, VOID
from edgeseg.synth.scene_config import AppearanceConfig, ClassAppearanceConfig

_CLASS_FIELDS = {GROUND: "ground", PALLET: "pallet", PERSON: "person", FORKLIFT: "forklift",
                 MARKER: "marker", VOID: "void"}

# Blackbody colour (linear RGB, normalised to luminance 1) at a few temperatures; between them
# linearly interpolated. Values from the CIE 1931 blackbody locus converted to linear sRGB.
_KELVIN = np.array([1500.0, 2000.0, 2700.0, 3500.0, 4500.0, 5500.0, 6500.0, 8000.0, 12000.0])
_KELVIN_RGB = np.array([
    [1.00, 0.39, 0.07], [1.00, 0.50, 0.16], [1.00, 0.64, 0.34], [1.00, 0.75, 0.52],
    [1.00, 0.86, 0.72], [1.00, 0.94, 0.88], [1.00, 1.00, 1.00], [0.88, 0.93, 1.00],
    [0.75, 0.84, 1.00]])
_LUMA = np.array([0.3, 0.59, 0.11])


def colour_of_temperature(kelvin: float) -> np.ndarray:
    """Linear RGB (3,) float64 of a light at ``kelvin`` (1500–12000 K), luminance 1."""
    rgb = np.array([np.interp(kelvin, _KELVIN, _KELVIN_RGB[:, c]) for c in range(3)])
    return rgb / float(rgb @ _LUMA)


def _groups(geometry: SceneGeometry) -> np.ndarray:
    """Group id (P,) per part: one per (class, instance) for objects with an instance id, one
    per (class, exact colour) for the building and clutter (instance 0)."""
    keys = []
    for p in range(geometry.num_parts):
        inst = int(geometry.instance[p])
        if inst > 0:
            keys.append((int(geometry.class_id[p]), inst, 0.0, 0.0, 0.0))
        else:
            r, g, b = (float(v) for v in geometry.albedo[p])
            keys.append((int(geometry.class_id[p]), 0, r, g, b))
    _, inverse = np.unique(np.array(keys, np.float64), axis=0, return_inverse=True)
    return inverse.reshape(-1)


def _hsv_shift(rgb: np.ndarray, hue_deg: float, sat_gain: float, val_gain: float) -> np.ndarray:
    """RGB (N, 3) in [0, 1] with hue rotated and saturation / value scaled, clipped to [0, 1]."""
    hsv = cv2.cvtColor(rgb.astype(np.float32).reshape(-1, 1, 3), cv2.COLOR_RGB2HSV)  # H in degrees
    hsv[..., 0] = np.mod(hsv[..., 0] + np.float32(hue_deg), 360.0)
    hsv[..., 1] = np.clip(hsv[..., 1] * np.float32(sat_gain), 0.0, 1.0)
    hsv[..., 2] = np.clip(hsv[..., 2] * np.float32(val_gain), 0.0, 1.0)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).reshape(-1, 3)


def _random_colour(rng: np.random.Generator, cfg: ClassAppearanceConfig) -> np.ndarray:
    hsv = np.array([[[rng.uniform(0.0, 360.0), rng.uniform(*cfg.random_saturation),
                      rng.uniform(*cfg.random_value)]]], np.float32)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).reshape(3).astype(np.float64)


def randomize_colours(geometry: SceneGeometry, config: AppearanceConfig,
                      rng: np.random.Generator) -> SceneGeometry:
    """A copy of ``geometry`` with every object's albedo redrawn from its class's ranges.

    Parts of one object move together (a pallet's boards keep their differences). Classes
    whose ranges are all zero keep their colours and consume no random numbers.
    """
    if not config.active or geometry.num_parts == 0:
        return geometry
    albedo = geometry.albedo.astype(np.float64).copy()
    groups = _groups(geometry)
    for g in range(int(groups.max()) + 1):
        parts = np.flatnonzero(groups == g)
        cfg: ClassAppearanceConfig = getattr(config, _CLASS_FIELDS[int(geometry.class_id[parts[0]])])
        if not cfg.active:
            continue
        colours = albedo[parts]
        if rng.random() < cfg.random_probability:
            mean = np.maximum(colours.mean(axis=0), 1e-3)
            # Same relative variation between the parts, around a new colour.
            albedo[parts] = np.clip(colours / mean * _random_colour(rng, cfg), 0.0, 1.0)
        else:
            hue = rng.uniform(-cfg.hue_deg, cfg.hue_deg)
            sat = 1.0 + rng.uniform(-cfg.saturation, cfg.saturation)
            val = 1.0 + rng.uniform(-cfg.value, cfg.value)
            albedo[parts] = _hsv_shift(colours, hue, sat, val)
    return replace(geometry, albedo=albedo.astype(np.float32))


__all__ = ["colour_of_temperature", "randomize_colours"]

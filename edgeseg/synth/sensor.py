"""Sensor models: Kinect v2-like time-of-flight depth and a colour camera (thesis § 3.1).

Depth: the ideal depth from the ray caster gets the errors a ToF camera shows — noise that
grows with distance and with weak signal, a working range, missing returns where the
returned amplitude is too weak (dark, far, grazing or specular-away surfaces) or saturates
(retro-reflective stripes up close), and flying pixels (mixtures of foreground and
background depth) along depth edges. Colour: exposure, white balance, vignetting, gamma,
optical and motion blur, shot and read noise.

Per-pixel arithmetic runs in blocks of pixels so that intermediates stay in cache; image
operations (blur, dilation) run on whole images with OpenCV. Random numbers are drawn block
by block in a fixed order, so results depend only on the generator's state.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from edgeseg.synth.scene_config import ColourSensorConfig, DepthSensorConfig
from edgeseg.synth.textures import smooth_noise

BLOCK_PX = 32768


def _blocks(n: int) -> list[slice]:
    return [slice(s, min(n, s + BLOCK_PX)) for s in range(0, n, BLOCK_PX)]


def random_normal(rng: np.random.Generator, n: int) -> np.ndarray:
    """n standard-normal float32 samples, seeded from ``rng``.

    OpenCV's generator is ~3x faster than numpy's for float32; seeding it from ``rng`` right
    before use keeps the result a function of ``rng``'s state (OpenCV's RNG is per thread).
    """
    out = np.empty((n, 1), np.float32)
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    cv2.randn(out, 0.0, 1.0)
    return out.reshape(-1)


def random_uniform(rng: np.random.Generator, n: int) -> np.ndarray:
    """n uniform float32 samples in [0, 1), seeded from ``rng`` (see ``random_normal``)."""
    out = np.empty((n, 1), np.float32)
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    cv2.randu(out, 0.0, 1.0)
    return out.reshape(-1)


def apply_tof_model(depth_m: np.ndarray, *, distance_m: np.ndarray, cos_incidence: np.ndarray,
                    reflectivity: np.ndarray, specular: np.ndarray, config: DepthSensorConfig,
                    rng: np.random.Generator) -> np.ndarray:
    """Measured depth from ideal depth, float32 (H, W) metres along the optical axis, 0 = none.

    depth_m: ideal z (H, W), 0 where the ray hit nothing; distance_m: ray length to the
    hit; cos_incidence: cosine between the ray and the surface normal; reflectivity:
    near-infrared reflectivity (≈ albedo luminance x material gain); specular: 0..1.
    """
    shape = depth_m.shape
    lo, hi = config.range_m
    far = np.float32(hi * 4)
    z = np.where(depth_m > 0, depth_m, far).astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    z_max, z_min = cv2.dilate(z, kernel).reshape(-1), cv2.erode(z, kernel).reshape(-1)
    blobs = (smooth_noise(rng, shape, 14) * np.float32(config.amplitude_variation)).reshape(-1)
    cos_grazing = np.float32(np.cos(np.radians(config.grazing_limit_deg)))
    min_amp = np.float32(max(config.min_amplitude, 1e-9))
    noise_a, noise_z = random_normal(rng, z.size), random_normal(rng, z.size)
    coin, mix_all = random_uniform(rng, z.size), random_uniform(rng, z.size)
    flat = [a.reshape(-1) for a in (z, distance_m, cos_incidence, reflectivity, specular)]
    out = np.zeros(z.size, np.float32)
    for block in _blocks(z.size):
        zb, dist, cos, refl, spec = (a[block] for a in flat)
        hit = zb < far
        d2 = np.maximum(dist * dist, np.float32(1e-6))
        cos = np.clip(cos, 0.0, 1.0)
        amplitude = refl * cos / d2
        # Specular surfaces send the light away from the sensor unless hit head-on.
        amplitude *= 1.0 - spec * (1.0 - cos**6)
        amplitude *= np.exp(blobs[block] + np.float32(0.15) * noise_a[block])
        valid = (hit & (amplitude > config.min_amplitude) & (amplitude < config.max_amplitude)
                 & (cos >= cos_grazing))
        # Noise: quadratic in distance, larger for weak returns (sigma ∝ 1/sqrt(amplitude)).
        weak = np.float32(0.5) + np.float32(0.5) / np.sqrt(np.maximum(amplitude / min_amp, 1.0))
        sigma = (np.float32(config.noise_floor_m) + np.float32(config.noise_at_1m_m) * d2) * weak
        noisy = zb + sigma * noise_z[block]
        # Flying pixels: a pixel straddling a depth edge returns a mixture of both depths.
        zmax, zmin = z_max[block], z_min[block]
        edge = (zmax - zmin) > np.float32(config.edge_jump_fraction) * zb
        flying = edge & valid & (coin[block] < config.flying_pixel_probability)
        other = np.where(zb - zmin < zmax - zb, zmax, zmin)
        mix = mix_all[block] * np.float32(0.7) + np.float32(0.15)
        # Mixing with "no return" (the background is out of range) mostly loses the pixel.
        valid &= ~(flying & (other >= far))
        noisy = np.where(flying & (other < far), noisy + mix * (other - noisy), noisy)
        valid &= (noisy >= lo) & (noisy <= hi)
        out[block] = np.where(valid, noisy, np.float32(0.0))
    return out.reshape(shape)


@functools.lru_cache(maxsize=4)
def _radius2(h: int, w: int) -> np.ndarray:
    """Squared distance from the image centre, 1 at the middle of each edge, float32 (H, W)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2
    r2.setflags(write=False)
    return r2


def apply_colour_model(radiance: np.ndarray, *, pixel_gain: np.ndarray, exposure: float,
                       white_balance: np.ndarray, config: ColourSensorConfig,
                       rng: np.random.Generator) -> np.ndarray:
    """8-bit RGB from linear radiance (H, W, 3) float32 (1 ≈ white at exposure 1).

    pixel_gain: (H, W) extra per-pixel gain (uneven lighting), multiplied with vignetting.
    """
    h, w = radiance.shape[:2]
    scale = w / 960.0  # blur and noise ranges are stated for a 960-pixel-wide image
    vignette = np.float32(rng.uniform(*config.vignetting) * 0.5)
    gain_px = (pixel_gain.astype(np.float32) * (np.float32(1.0) - vignette * _radius2(h, w)))
    gain_px = gain_px.reshape(-1, 1)
    gain_rgb = (np.float32(exposure) * np.asarray(white_balance, np.float32))[None, :]
    flat = radiance.reshape(-1, 3)
    image = np.empty_like(flat)
    inv_gamma = 1.0 / config.gamma
    for block in _blocks(flat.shape[0]):
        linear = flat[block] * gain_px[block]
        linear *= gain_rgb
        np.clip(linear, 0.0, 1.0, out=linear)
        image[block] = cv2.pow(linear, inv_gamma)
    image *= np.float32(255.0)
    image = image.reshape(h, w, 3)
    sigma = float(rng.uniform(*config.blur_sigma_px)) * scale
    if sigma > 0.2:
        image = cv2.GaussianBlur(image, (0, 0), sigma)
    length = float(rng.uniform(*config.motion_blur_px)) * scale
    if length >= 1.5:
        size = int(np.ceil(length)) | 1
        kernel = np.zeros((size, size), np.float32)
        angle = rng.uniform(0, np.pi)
        c = size // 2
        dx, dy = np.cos(angle) * length / 2, np.sin(angle) * length / 2
        cv2.line(kernel, (int(round(c - dx)), int(round(c - dy))),
                 (int(round(c + dx)), int(round(c + dy))), 1.0, 1, cv2.LINE_AA)
        kernel /= kernel.sum()
        image = cv2.filter2D(image, -1, kernel)
    read2 = np.float32(rng.uniform(*config.noise_sigma) ** 2)
    shot = np.float32(rng.uniform(*config.shot_noise))
    flat = image.reshape(-1, 1)
    gauss = random_normal(rng, flat.shape[0]).reshape(-1, 1)
    out = np.empty(flat.shape, np.uint8)
    for block in _blocks(flat.shape[0]):
        values = flat[block]
        # sigma² = read² + shot·value; OpenCV's saturating add rounds and clips to 8 bit.
        sigma = cv2.sqrt(cv2.addWeighted(values, float(shot), values, 0.0, float(read2)))
        out[block] = cv2.add(values, cv2.multiply(sigma, gauss[block]), dtype=cv2.CV_8U)
    return out.reshape(h, w, 3)

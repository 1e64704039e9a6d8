# Appearance-shift TEST family (issue 14; never used in training): the default warehouse's
# objects under sodium-like warm light (2000-2400 K), a strong low key light, dim ambient,
# a second light, a noisy and blurred colour sensor.
name: shift_lighting
description: Default palette and layout under dim warm sodium-like light with a noisy camera.
lighting:
  ambient: [0.08, 0.18]
  key: [0.7, 1.3]
  key_elevation_deg: [15.0, 35.0]
  exposure: [1.3, 2.0]
  white_balance: 0.05
  unevenness: [0.3, 0.6]
  colour_temperature_k: [2000.0, 2400.0]
  extra_lights: [1, 1]
  extra_intensity: [0.2, 0.4]
colour_sensor:
  noise_sigma: [5.0, 9.0]
  blur_sigma_px: [0.8, 1.5]

# Built-in appearance conditions. Each episode samples concrete values from these ranges.
# Ranges are [low, high]; a single number is a fixed value. Units: brightness/contrast/gamma are
# factors (1 = nominal), colour temperature in kelvin, noise in 0..255 grey levels, exposure in ms.
conditions:
  nominal:
    description: Even office light, neutral white balance, a little sensor noise.
    brightness: [0.95, 1.05]
    contrast: [0.95, 1.05]
    noise_std: [1.0, 2.5]
  dim:
    description: Evening light, a third of nominal exposure, more sensor noise.
    brightness: [0.28, 0.42]
    gamma: [1.0, 1.15]
    noise_std: [3.0, 5.0]
    exposure_ms: [16, 25]
  bright:
    description: Sunlit room; the camera over-exposes and washes out contrast.
    brightness: [1.6, 2.1]
    contrast: [0.75, 0.9]
    gamma: [0.8, 0.95]
  shadows:
    description: Hard shadows of furniture and people across the floor and the line.
    brightness: [0.9, 1.1]
    shadow_bands: [1, 3]
    shadow_blobs: [2, 5]
    shadow_darkness: [0.3, 0.5]
  spotlight:
    description: Pools of light from ceiling spots and a dark vignette.
    brightness: [0.7, 0.85]
    spotlights: [2, 4]
    spotlight_gain: [0.6, 1.2]
    vignette: [0.3, 0.5]
  warm:
    description: Warm tungsten light, 2700-3300 K.
    color_temp_k: [2700, 3300]
    brightness: [0.85, 1.0]
  cool:
    description: Cool overcast daylight, 7500-9500 K.
    color_temp_k: [7500, 9500]
  textured:
    description: A different floor each episode, with tinted floors and lines, worn tape.
    floor_textures: [plain, noise, tiles, wood, carpet]
    floor_color_jitter: 30
    line_color_jitter: 12
    line_width_scale: [0.9, 1.25]
    line_wear: [0.0, 0.25]
  noisy:
    description: A cheap camera streaming over Wi-Fi - sensor noise, blur and JPEG artifacts.
    noise_std: [4.0, 8.0]
    blur_sigma_px: [0.6, 1.2]
    jpeg_quality: [35, 70]
  mixed:
    description: Moderate randomization of everything, for training.
    brightness: [0.6, 1.4]
    contrast: [0.8, 1.15]
    gamma: [0.85, 1.15]
    color_temp_k: [3500, 7500]
    vignette: [0.0, 0.3]
    spotlights: [0, 2]
    spotlight_gain: [0.2, 0.5]
    shadow_bands: [0, 1]
    shadow_blobs: [0, 2]
    shadow_darkness: [0.6, 0.8]
    floor_textures: [plain, noise, tiles, wood, carpet]
    floor_color_jitter: 30
    line_color_jitter: 10
    line_width_scale: [0.9, 1.2]
    line_wear: [0.0, 0.2]
    noise_std: [1.0, 4.0]
    blur_sigma_px: [0.0, 0.8]

"""A small procedural texture image for demo objects."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_texture(path: Path, rng: np.random.Generator, size: int = 64) -> Path:
    """Write a (size, size) RGB PNG: a tinted checker with grain, so UV mistakes show."""
    from PIL import Image

    yy, xx = np.mgrid[0:size, 0:size]
    checker = ((xx // 8 + yy // 8) % 2).astype(np.float64)
    tint = rng.uniform(0.3, 1.0, size=3)
    grain = rng.uniform(0.85, 1.0, size=(size, size, 1))
    rgb = (0.55 + 0.45 * checker)[..., None] * tint * grain
    Image.fromarray((rgb * 255).astype(np.uint8), "RGB").save(path)
    return path

"""The synthetic images' "real" look (``gaafdex synth dataset --look real``): surfaces from
photographs that scikit-image ships (``skimage/data``: brick, gravel, grass, and grayscale
photos), tool materials beyond flat colours (plastic, rubberised grip, metal: Blinn–Phong
highlights), several lights with shadows, and a camera's blur, noise and JPEG artefacts.

The ``plain`` look is the generator's first one (Lambert under one light, procedural
textures) and draws nothing from the random stream, so it stays bit for bit as before.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import cv2
import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.meshes import MeshPart, Texture

LOOKS = ("plain", "real")
#: Photographs of surfaces (and grayscale photos used as surfaces) in skimage/data.
SURFACE_PHOTOS = ("brick.png", "gravel.png", "grass.png", "coffee.png", "chelsea.png",
                  "rocket.jpg", "camera.png")
#: (name, specular strength, shininess, albedo gain) of the tool materials.
MATERIALS = (("plastic", 0.25, 30.0, 1.0), ("rubber", 0.03, 4.0, 0.45),
             ("metal", 0.6, 80.0, 0.8))


def check_look(look: str) -> str:
    """``look`` if it is one of :data:`LOOKS`, else an :class:`InputError`."""
    if look not in LOOKS:
        raise InputError(None, "--look", f"one of {', '.join(LOOKS)}", look)
    return look


@lru_cache(maxsize=len(SURFACE_PHOTOS))
def photo(name: str) -> np.ndarray:
    """A photograph of skimage's data folder as grayscale H×W float in [0, 1] (read as a
    file of the installed package; skimage itself is not imported)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.find_spec("skimage")
    if spec is None or not spec.submodule_search_locations:
        raise InputError(None, "scikit-image", "the scikit-image package (its photographs "
                         "are the real look's surfaces)", "not installed")
    path = Path(next(iter(spec.submodule_search_locations))) / "data" / name
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(path, None, "a photograph that scikit-image ships", "unreadable")
    return img.astype(np.float64) / 255.0


def surface_texture(rng: np.random.Generator) -> Texture:
    """A random photograph as a surface texture, 1–4 mm a pixel, 30–70 % strong."""
    return Texture("photo", float(rng.uniform(0.001, 0.004)), float(rng.uniform(0.3, 0.7)),
                   photo=photo(str(rng.choice(SURFACE_PHOTOS))))


def dress_surroundings(meshes: list[MeshPart], rng: np.random.Generator) -> list[MeshPart]:
    """The table, floor and walls with photographs for surfaces."""
    return [replace(m, texture=surface_texture(rng))
            if m.name in ("table", "floor", "wall") else m for m in meshes]


def dress_tool(meshes: list[MeshPart], rng: np.random.Generator) -> list[MeshPart]:
    """Each tool part made of a material (plastic, rubber or metal) and, now and then, a
    fine photographic grain (a grip's texture)."""
    out = []
    for m in meshes:
        name, ks, shininess, gain = MATERIALS[int(rng.integers(len(MATERIALS)))]
        rgb = tuple(float(np.clip(c * gain, 0, 1)) for c in m.rgb)
        if name == "metal":
            grey = float(np.mean(m.rgb)) * 0.5 + 0.35
            rgb = (grey, grey, grey * 1.02)
        texture = m.texture
        if m.image is None and rng.uniform() < 0.3:
            texture = Texture("photo", float(rng.uniform(0.0003, 0.001)),
                              float(rng.uniform(0.1, 0.4)), photo=photo("gravel.png"))
        out.append(replace(m, rgb=rgb, texture=texture, specular=(ks, shininess)))
    return out


def lights(rng: np.random.Generator) -> list[tuple[np.ndarray, float]]:
    """A key light from above and one or two fill lights (directions into the scene)."""
    out = []
    for k in range(int(rng.integers(2, 4))):
        az = rng.uniform(0, 2 * np.pi)
        el = rng.uniform(np.radians(40 if k == 0 else 15), np.radians(85 if k == 0 else 60))
        d = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        out.append((d, float(rng.uniform(0.6, 0.9) if k == 0 else rng.uniform(0.15, 0.35))))
    return out


def camera_effects(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A camera's defocus or motion blur, sensor noise and JPEG artefacts on an RGB image."""
    img = image.astype(np.float32)
    sigma = float(rng.uniform(0.0, 1.1))
    if sigma > 0.3:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), sigma), np.float32)
    img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(rng.uniform(1.0, 5.0))
    out = np.clip(np.round(img), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", out[..., ::-1],
                           [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(55, 96))])
    decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
    assert decoded is not None, "OpenCV could not JPEG-encode an image it made"
    return np.ascontiguousarray(decoded[..., ::-1])

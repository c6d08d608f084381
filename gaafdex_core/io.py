"""File I/O: images, depth and heatmap PNGs, JSON — and the one atomic write they all use.

Every file the project writes goes through :func:`atomic_write`: a temporary file beside the
target, fsync, rename over the target, fsync of the folder, so that a crash leaves the old
file or the new one, never a torn one. The temporary file is created with mode 0666 and the
process umask applies as for any new file (no umask is read or changed).

Reading checks a PNG's or JPEG's start and end markers and the size its header claims
before decoding, then decodes PNGs with Pillow and JPEGs with simplejpeg (libjpeg-turbo) in
strict mode: both raise on corrupt data where OpenCV prints a libpng/libjpeg line to stderr
and returns garbage (a corrupt JPEG that keeps its end marker decodes "fine" in OpenCV).
"""

from __future__ import annotations

import json
import os
import stat
import threading
from collections.abc import Callable
from io import BytesIO
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import simplejpeg
from PIL import Image, PngImagePlugin

from gaafdex_core.errors import InputError

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"IEND\xaeB`\x82"


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Create ``path`` atomically: ``write(tmp)`` fills a temporary file in the same folder,
    which is then fsynced and renamed over ``path``; the folder is fsynced last."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}."
                         f"{os.urandom(4).hex()}.tmp")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def _write_bytes(path: Path, data: bytes) -> None:
    path.write_bytes(data)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: _write_bytes(tmp, data))


# ---------------------------------------------------------------------------- images


def max_image_pixels() -> int:
    """The largest image (width × height) decoded: ``$GAAFDEX_MAX_IMAGE_PIXELS``, else 100
    million (a 16-bit 12,000 × 8,000 depth map); a small file can claim a huge image."""
    value = os.environ.get("GAAFDEX_MAX_IMAGE_PIXELS", "")
    return int(value) if value.isdigit() and int(value) > 0 else 100_000_000


def header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR or a JPEG's frame header, without decoding."""
    if data.startswith(_PNG_MAGIC) and len(data) >= 24 and data[12:16] == b"IHDR":
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    i = 2
    while data.startswith(b"\xff\xd8") and i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # a frame header
            return (int.from_bytes(data[i + 7:i + 9], "big"),
                    int.from_bytes(data[i + 5:i + 7], "big"))
        i += 2 + length
    return None


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of a PNG or JPEG from its header, without decoding it."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)  # a JPEG's frame header follows its EXIF/ICC segments
    except OSError as err:
        raise InputError(path, None, "a readable image file", str(err)) from None
    size = header_size(head)
    if size is None:
        raise InputError(path, None, "a PNG or JPEG whose header gives its size",
                         "no readable size in the first 64 KiB")
    return size


def read_image_file(path: str | Path, *, field_name: str,
                    expect_size: tuple[int, int] | None = None) -> np.ndarray:
    """Decode a PNG or JPEG (H×W uint8/uint16, or H×W×3/4 in RGB(A) order) after checking
    that the file is whole and that the size its header claims is below
    :func:`max_image_pixels` and, when given, is ``expect_size`` (width, height): a
    decompression bomb is refused before it is decoded, corrupt data is refused when decoded."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, field_name, "an existing image file", "no such file") from None
    except OSError as err:
        raise InputError(path, field_name, "a readable image file", str(err)) from None
    return decode_image_bytes(data, path, field_name=field_name, expect_size=expect_size,
                              what=f"a PNG or JPEG file (from its suffix "
                              f"'{path.suffix.lower()}')")


def decode_image_bytes(data: bytes, source: str | Path, *, field_name: str,
                       expect_size: tuple[int, int] | None = None,
                       what: str = "PNG or JPEG data") -> np.ndarray:
    """:func:`read_image_file` on bytes already read (``source`` names them in errors: a
    file, or a bag's topic and time)."""
    path = Path(source)
    if data.startswith(_PNG_MAGIC):
        if not data.rstrip(b"\0").endswith(_PNG_END):
            raise InputError(path, field_name, "a complete PNG file", "a truncated PNG (no IEND)")
    elif data.startswith(b"\xff\xd8"):
        if not data.rstrip(b"\0").endswith(b"\xff\xd9"):
            raise InputError(path, field_name, "a complete JPEG file",
                             "a truncated JPEG (no end marker)")
    else:
        raise InputError(source, field_name, what, "an unrecognised file header")
    size = header_size(data)
    if size is None:
        raise InputError(path, field_name, "a PNG or JPEG whose header gives its size",
                         "no readable size in the header")
    if size[0] * size[1] > max_image_pixels():
        raise InputError(path, field_name, f"an image of at most {max_image_pixels():,} "
                         "pixels ($GAAFDEX_MAX_IMAGE_PIXELS)", f"{size[0]}×{size[1]}")
    if expect_size is not None and tuple(size) != tuple(expect_size):
        raise InputError(path, field_name, f"the capture's size {expect_size[0]}×"
                         f"{expect_size[1]} (W×H)", f"{size[0]}×{size[1]}")
    decode = _decode_png if data.startswith(_PNG_MAGIC) else _decode_jpeg
    return decode(data, path, field_name)


def _decode_png(data: bytes, path: Path, field_name: str) -> np.ndarray:
    bit_depth, colour_type = data[24], data[25]
    if bit_depth == 16 and colour_type != 0:  # Pillow would quietly drop to 8 bits
        raise InputError(path, field_name, "an 8-bit colour PNG or a grayscale PNG",
                         f"a 16-bit PNG of colour type {colour_type}")
    try:
        # The class itself, not Image.open: our own size check above replaces Pillow's
        # decompression-bomb check (which warns on stderr between its limit and twice it).
        image: Image.Image = PngImagePlugin.PngImageFile(BytesIO(data))
        if image.mode == "P":
            image = image.convert("RGBA" if "transparency" in image.info else "RGB")
        elif image.mode in ("1", "LA", "PA"):
            image = image.convert("L" if image.mode == "1" else "RGBA")
        array = np.asarray(image)
    except (OSError, SyntaxError, ValueError) as err:
        raise InputError(path, field_name, "a PNG that decodes",
                         f"corrupt data ({err})") from None
    if bit_depth == 16:
        return array.astype(np.uint16)
    return np.ascontiguousarray(array)


def _decode_jpeg(data: bytes, path: Path, field_name: str) -> np.ndarray:
    try:
        colorspace = simplejpeg.decode_jpeg_header(data)[2]
    except ValueError as err:
        raise InputError(path, field_name, "a JPEG that decodes",
                         f"corrupt data ({err})") from None
    if colorspace not in ("Gray", "YCbCr", "RGB"):
        raise InputError(path, field_name, "a colour or grayscale JPEG", f"a {colorspace} JPEG")
    gray = colorspace == "Gray"
    try:
        image = simplejpeg.decode_jpeg(data, colorspace="GRAY" if gray else "RGB",
                                       strict=True)
    except ValueError as err:
        raise InputError(path, field_name, "a JPEG that decodes",
                         f"corrupt data ({err})") from None
    return image[:, :, 0] if gray else image


def read_color(path: str | Path, *, expect_size: tuple[int, int] | None = None) -> np.ndarray:
    """An 8-bit colour image file as H×W×3 uint8 RGB (``expect_size``: its width, height;
    grayscale is repeated, an alpha channel dropped)."""
    image = read_image_file(path, field_name="color", expect_size=expect_size)
    if image.dtype != np.uint8:
        raise InputError(path, "color", "an 8-bit colour image", f"{image.dtype} pixels")
    if image.ndim == 2:
        return np.ascontiguousarray(np.repeat(image[:, :, None], 3, axis=2))
    return np.ascontiguousarray(image[:, :, :3])


def read_depth_png(path: str | Path, depth_scale: float, *,
                   expect_size: tuple[int, int] | None = None) -> np.ndarray:
    """A 16-bit depth PNG (value / depth_scale = metres, 0 = invalid) as float32 metres."""
    image = read_image_file(path, field_name="depth", expect_size=expect_size)
    if image.ndim != 2:
        raise InputError(path, "depth", "a single-channel 16-bit depth image",
                         f"{image.shape[2]} channels")
    if image.dtype != np.uint16:
        raise InputError(path, "depth", "a 16-bit depth image (uint16)",
                         f"{image.dtype} pixels (an 8-bit PNG cannot hold depth)")
    depth = image.astype(np.float32) / np.float32(depth_scale)
    depth[image == 0] = np.nan
    return depth


def read_heatmap(path: str | Path, *, size: tuple[int, int] | None = None) -> np.ndarray:
    """A grayscale heatmap image (8 or 16 bit; AGD20K: 0–255) as float32 H×W in [0, 1].

    ``size`` (width, height), when given, is the size the heatmap must have.
    """
    image = read_image_file(path, field_name="heatmap")
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image[:, :, :3]), cv2.COLOR_RGB2GRAY)
    scale = 65535.0 if image.dtype == np.uint16 else 255.0
    heat = image.astype(np.float32) / np.float32(scale)
    if size is not None and (heat.shape[1], heat.shape[0]) != tuple(size):
        raise InputError(path, "heatmap", f"the capture's size {size[0]}×{size[1]} (W×H)",
                         f"{heat.shape[1]}×{heat.shape[0]}")
    return heat


def encode_image(image: np.ndarray, suffix: str = ".png", *, quality: int = 92) -> bytes:
    """An image array as PNG or JPEG bytes (RGB arrays are converted to OpenCV's BGR)."""
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if suffix in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(suffix, image, params)
    if not ok:
        raise OSError(f"OpenCV could not encode a {image.dtype} image of shape {image.shape}")
    return buf.tobytes()


def write_image(path: str | Path, image: np.ndarray, *, quality: int = 92) -> Path:
    """Write an image atomically: JPEG for ``.jpg``/``.jpeg`` (``quality``), PNG otherwise."""
    suffix = Path(path).suffix.lower()
    if suffix not in (".png", ".jpg", ".jpeg"):
        raise InputError(path, None, "an output file named .png, .jpg or .jpeg", suffix or
                         "no suffix")
    return atomic_write_bytes(path, encode_image(image, suffix, quality=quality))


def write_heatmap(path: str | Path, heatmap: np.ndarray) -> Path:
    """Write a heatmap in [0, 1] as an 8-bit grayscale PNG (AGD20K: 0–255), atomically."""
    u8 = np.round(np.clip(np.nan_to_num(heatmap), 0, 1) * 255).astype(np.uint8)
    return atomic_write_bytes(path, encode_image(u8))


# ---------------------------------------------------------------------------- JSON


def write_json(path: str | Path, obj: Any) -> Path:
    """Write JSON atomically."""
    return atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def read_json(path: str | Path, *, field_name: str | None = None) -> Any:
    """Read a JSON file; a missing or malformed one, or one that is not a regular file (a
    FIFO would block the reader for ever), raises :class:`InputError`."""
    path = Path(path)
    try:
        if not stat.S_ISREG(path.stat().st_mode):
            raise InputError(path, field_name, "a regular JSON file",
                             "a folder" if path.is_dir() else "a FIFO, socket or device")
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, field_name, "an existing JSON file", "no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(path, field_name, "valid JSON", str(err)) from None
    except RecursionError:
        raise InputError(path, field_name, "JSON nested less deeply",
                         "more levels than Python can read") from None
    except OSError as err:  # a folder, unreadable, …
        raise InputError(path, field_name, "a readable JSON file", err.strerror or str(err)
                         ) from None


def beside_checkpoint(checkpoint: str | Path, suffix: str) -> Path:
    """A checkpoint's companion file ``<stem><suffix>`` beside its ``<stem>.json`` (the path
    may name the ``.json``, the ``.safetensors`` or the stem itself)."""
    p = Path(checkpoint)
    stem = p.with_suffix("") if p.suffix in (".json", ".safetensors") else p
    return stem.with_name(stem.name + suffix)

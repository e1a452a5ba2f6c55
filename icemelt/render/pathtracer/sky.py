"""Sky light: every sky becomes an equirectangular radiance image looked up bilinearly.

Image convention (lat-long, z up): column u = azimuth atan2(y, x) / (2 pi) from
the +x axis, counter-clockwise seen from above, wrapping; row v = polar angle
acos(z) / pi, row 0 straight up. A uniform sky is a 1 x 1 image; the procedural
sky is rendered into a 128 x 64 image on the host. Radiance is linear RGB in
the scene's radiance unit (see :mod:`icemelt.scene.render_schema`).

Image files are read with imageio: ``.hdr`` and ``.exr`` as linear radiance,
8-bit files (``.png``, ``.jpg``) as sRGB and decoded to linear. Where imageio has
no Radiance reader (its FreeImage plugin needs a library download), ``.hdr``
files are read by :func:`read_radiance_hdr` here.
"""
import math
import warnings
from pathlib import Path

import numpy as np
import taichi as ti

from icemelt.render.pathtracer.tonemap import srgb_decode
import imageio.v3 as iio

PROCEDURAL_SIZE = (64, 128)  # rows, columns


class SkyError(ValueError):
    """A sky image that cannot be read (message is one line)."""


def procedural_sky(sky, size=PROCEDURAL_SIZE) -> np.ndarray:
    """(rows, cols, 3) float32 radiance: ``horizon`` to ``zenith`` with sqrt(z) above
    the horizon, fading to ``below`` within about 7 degrees under it."""
    rows, cols = size
    theta = (np.arange(rows) + 0.5) / rows * math.pi
    z = np.cos(theta)[:, None]
    zen, hor, bel = (np.asarray(c, np.float64) for c in (sky.zenith, sky.horizon, sky.below))
    up = np.sqrt(np.clip(z, 0.0, 1.0))
    down = np.clip(-z * 8.0, 0.0, 1.0)
    col = np.where(z >= 0, hor + (zen - hor) * up, hor + (bel - hor) * down)
    img = np.repeat(col[:, None, :], cols, axis=1).reshape(rows, cols, 3)
    return (img * sky.intensity).astype(np.float32)


def read_radiance_hdr(path) -> np.ndarray:
    """Read a Radiance RGBE ``.hdr`` file (flat or run-length encoded scanlines,
    ``-Y H +X W`` orientation) into (H, W, 3) float32 linear radiance."""
    data = Path(path).read_bytes()
    pos = 0
    header = []
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise SkyError(f"{path}: not a Radiance HDR file (no header end)")
        line = data[pos:end].decode("latin-1").strip()
        pos = end + 1
        if not line:
            break
        header.append(line)
    if not header or not header[0].startswith("#?"):
        raise SkyError(f"{path}: not a Radiance HDR file")
    if any(h.startswith("FORMAT=") and "32-bit_rle_rgbe" not in h for h in header):
        raise SkyError(f"{path}: only the 32-bit_rle_rgbe format is supported")
    end = data.find(b"\n", pos)
    dims = data[pos:end].decode("latin-1").split()
    pos = end + 1
    if len(dims) != 4 or dims[0] != "-Y" or dims[2] != "+X":
        raise SkyError(f"{path}: unsupported orientation {' '.join(dims)!r} (want -Y H +X W)")
    h, w = int(dims[1]), int(dims[3])
    buf = np.frombuffer(data, np.uint8, offset=pos)
    rgbe = np.empty((h, w, 4), np.uint8)
    i = 0
    for y in range(h):
        if 8 <= w < 32768 and buf[i] == 2 and buf[i + 1] == 2 and (buf[i + 2] << 8 | buf[i + 3]) == w:
            i += 4
            for c in range(4):
                x = 0
                while x < w:
                    count = int(buf[i])
                    i += 1
                    if count > 128:
                        count -= 128
                        rgbe[y, x:x + count, c] = buf[i]
                        i += 1
                    else:
                        rgbe[y, x:x + count, c] = buf[i:i + count]
                        i += count
                    x += count
        else:
            rgbe[y] = buf[i:i + 4 * w].reshape(w, 4)
            i += 4 * w
    e = rgbe[..., 3].astype(np.int32)
    scale = np.where(e > 0, np.ldexp(1.0, e - 136), 0.0)
    return (rgbe[..., :3].astype(np.float64) * scale[..., None]).astype(np.float32)


def read_sky_image(path) -> np.ndarray:
    """(H, W, 3) float32 linear radiance from an image file; raises SkyError."""

    path = Path(path)
    if not path.is_file():
        raise SkyError(f"sky image {str(path)!r} does not exist")
    try:
        with warnings.catch_warnings():  # imageio warns while probing legacy plugins
            warnings.simplefilter("ignore", DeprecationWarning)
            img = np.asarray(iio.imread(path))
    except Exception as err:  # imageio raises many types; the reason goes in the message
        if path.suffix.lower() == ".hdr":
            img = read_radiance_hdr(path)
        else:
            raise SkyError(f"cannot read sky image {str(path)!r}: {' '.join(str(err).split())}") from None
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] < 3:
        raise SkyError(f"sky image {str(path)!r} has shape {img.shape}, want (H, W, 3 or 4)")
    img = img[..., :3]
    if img.dtype == np.uint8:
        img = srgb_decode(img.astype(np.float32) / 255.0)
    elif img.dtype == np.uint16:
        img = srgb_decode(img.astype(np.float32) / 65535.0)
    img = np.asarray(img, np.float32)
    if not np.all(np.isfinite(img)) or img.min() < 0:
        raise SkyError(f"sky image {str(path)!r} holds negative or non-finite values")
    return img


def sky_image(sky, resolve=None) -> np.ndarray:
    """The radiance image for ``scene.render.sky``; ``resolve`` maps the scene's
    relative path to a file (LoadedScene.resolve)."""
    if sky.type == "uniform":
        return (np.asarray(sky.color, np.float32) * sky.intensity).reshape(1, 1, 3)
    if sky.type == "procedural":
        return procedural_sky(sky)
    path = resolve(sky.path) if resolve is not None else Path(sky.path)
    return read_sky_image(path) * np.float32(sky.intensity)


@ti.func
def sky_radiance(sky: ti.template(), d, rotation: ti.f32):
    """Bilinear lookup of the equirectangular ``sky`` (H, W) vec3 in direction unit d
    (a 1 x 1 image, the uniform sky, is returned without the lookup)."""
    rows = sky.shape[0]
    cols = sky.shape[1]
    out = sky[0, 0]
    if rows > 1 or cols > 1:
        phi = ti.atan2(d.y, d.x) - rotation
        u = phi / (2.0 * math.pi)
        u = u - ti.floor(u)
        v = ti.acos(ti.math.clamp(d.z, -1.0, 1.0)) / math.pi
        x = u * cols - 0.5
        y = ti.math.clamp(v * rows - 0.5, 0.0, rows - 1.0)
        x0f = ti.floor(x)
        y0f = ti.floor(y)
        fx = x - x0f
        fy = y - y0f
        x0 = ti.cast(x0f, ti.i32) % cols
        x0 = x0 + cols if x0 < 0 else x0
        x1 = (x0 + 1) % cols
        y0 = ti.cast(y0f, ti.i32)
        y1 = ti.min(y0 + 1, rows - 1)
        top = sky[y0, x0] * (1.0 - fx) + sky[y0, x1] * fx
        bot = sky[y1, x0] * (1.0 - fx) + sky[y1, x1] * fx
        out = top * (1.0 - fy) + bot * fy
    return out

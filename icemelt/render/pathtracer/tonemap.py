"""From linear radiance to display pixels: exposure, tone curve, sRGB encoding.

``to_srgb8(hdr, curve, exposure)`` = ``round(255 * srgb_encode(curve(hdr * 2^exposure)))``
per channel. Curves map 0 to 0, are non-decreasing and saturate at 1:

* ``aces``: Narkowicz 2015 fit of the ACES reference rendering transform,
  ``x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14)``, clipped to [0, 1]
  (input taken as is, no 0.6 pre-scale);
* ``filmic``: Hable 2010 (Uncharted 2) curve with its published constants,
  exposure bias 2 and white point 11.2, normalised so that the white point maps to 1.

Works on numpy arrays of any shape (last axis usually RGB), on the host: one
vectorised pass over a frame, no per-pixel Python loop.
"""
import numpy as np

CURVES = ("aces", "filmic")

_HABLE = dict(a=0.15, b=0.50, c=0.10, d=0.20, e=0.02, f=0.30)
_HABLE_WHITE = 11.2
_HABLE_BIAS = 2.0


def aces(x: np.ndarray) -> np.ndarray:
    x = np.maximum(np.asarray(x, np.float64), 0.0)
    y = x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14)
    return np.clip(y, 0.0, 1.0)


def _hable(x):
    a, b, c, d, e, f = (_HABLE[k] for k in "abcdef")
    return (x * (a * x + c * b) + d * e) / (x * (a * x + b) + d * f) - e / f


def filmic(x: np.ndarray) -> np.ndarray:
    x = np.maximum(np.asarray(x, np.float64), 0.0)
    return np.clip(_hable(_HABLE_BIAS * x) / _hable(_HABLE_WHITE), 0.0, 1.0)


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 transfer function, linear [0, 1] -> encoded [0, 1]."""
    c = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """Inverse of :func:`srgb_encode` (float32 out)."""
    c = np.clip(np.asarray(encoded, np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4)).astype(np.float32)


def tone_map(hdr: np.ndarray, curve: str = "aces", exposure: float = 0.0) -> np.ndarray:
    """Display-linear values in [0, 1] (float64) from radiance ``hdr`` (ru)."""
    if curve not in CURVES:
        raise ValueError(f"unknown tone curve {curve!r}; choose one of {', '.join(CURVES)}")
    x = np.asarray(hdr, np.float64) * (2.0 ** float(exposure))
    return aces(x) if curve == "aces" else filmic(x)


def to_srgb8(hdr: np.ndarray, curve: str = "aces", exposure: float = 0.0) -> np.ndarray:
    """uint8 sRGB pixels of the same shape as ``hdr``."""
    enc = srgb_encode(tone_map(hdr, curve, exposure))
    return np.round(enc * 255.0).astype(np.uint8)

"""Denoising of path-traced frames with Intel Open Image Denoise (OIDN).

OIDN's ``RT`` filter (Áfra 2019-2024, https://www.openimagedenoise.org) is a U-Net
trained on path-traced images; given the noisy HDR colour and the first-hit albedo
and normal of the same pixels (:meth:`PathTracer.features`) it keeps texture and
geometric edges that the colour alone would blur. It runs through the ``pyoidn``
bindings: on a CUDA device when Taichi runs on CUDA and PyTorch sees the GPU,
otherwise on the CPU.
"""
from __future__ import annotations

import logging
from typing import Optional

import numpy as np

log = logging.getLogger(__name__)


class DenoiseUnavailable(RuntimeError):
    """pyoidn cannot be imported or OIDN has no usable device."""


def _pyoidn():
    try:
        import pyoidn  # optional at run time: without it the pictures are not denoised
    except ImportError as err:  # the package is a main dependency; this is a broken install
        raise DenoiseUnavailable(f"render.denoise needs pyoidn (pip install pyoidn): {err}") from None
    return pyoidn


def _cuda_torch(arch: Optional[str]):
    """torch when frames come from a CUDA Taichi and torch sees a GPU, else None."""
    if arch != "cuda":
        return None
    try:
        import torch  # optional: only to hand CUDA frames to the denoiser without a copy
    except ImportError:
        return None
    return torch if torch.cuda.is_available() else None


class Denoiser:
    """OIDN ``RT`` filters on one device, reused frame after frame.

    Per frame (OIDN's recommended use with noisy auxiliary images): the albedo and
    the normal are each filtered first (the RT filter with only that image bound),
    then the HDR colour is filtered with the cleaned albedo and normal and
    ``cleanAux`` on, so the noise of the features is not mistaken for detail.
    ``arch``: Taichi's backend name; ``cuda`` puts the filter on the GPU when PyTorch
    can reach it (the images go there as tensors), anything else on the CPU.
    """

    def __init__(self, arch: Optional[str] = None, quality: str = "high"):
        pyoidn = _pyoidn()
        self._oidn = pyoidn
        self._torch = _cuda_torch(arch)
        if self._torch is not None:
            self.device = pyoidn.Device.from_torch(self._torch.device("cuda"))
        else:
            self.device = pyoidn.Device(pyoidn.OIDN_DEVICE_TYPE_CPU)
        self.device.commit()
        self._check("device")
        self.on_gpu = self._torch is not None
        self._quality = {"high": pyoidn.OIDN_QUALITY_HIGH, "balanced": pyoidn.OIDN_QUALITY_BALANCED,
                         "fast": pyoidn.OIDN_QUALITY_FAST}[quality]
        self._filters = {}
        log.info("denoising with Open Image Denoise on the %s", "GPU (CUDA)" if self.on_gpu else "CPU")

    def _check(self, what: str) -> None:
        err = self.device.get_error()
        if err:
            raise DenoiseUnavailable(f"Open Image Denoise: {what}: {' '.join(str(err).split())}")

    def _run(self, key: str, images, hdr: bool, clean_aux: bool):
        """One RT filter execution; ``images``: slot name -> contiguous array/tensor."""
        o = self._oidn
        flt = self._filters.get(key)
        if flt is None:
            flt = self._filters[key] = o.Filter(self.device, o.OIDN_FILTER_TYPE_RT)
        for name, img in images.items():
            flt.set_image(name, img, o.OIDN_FORMAT_FLOAT3, img.shape[1], img.shape[0])
        flt.set_bool("hdr", hdr)
        flt.set_bool("cleanAux", clean_aux)
        flt.set_quality(self._quality)
        flt.commit()
        flt.execute()
        self._check(f"{key} filter")

    def __call__(self, color: np.ndarray, albedo: Optional[np.ndarray] = None,
                 normal: Optional[np.ndarray] = None) -> np.ndarray:
        """Filtered (h, w, 3) float32 of linear HDR ``color`` (ru, >= 0), guided by
        ``albedo`` in [0, 1] and ``normal`` in [-1, 1] (same shape, either may be None)."""
        o = self._oidn
        prep = lambda a, lo, hi: np.ascontiguousarray(np.clip(a, lo, hi), np.float32)  # noqa: E731
        host = {"color": prep(color, 0.0, np.inf)}
        if albedo is not None:
            host["albedo"] = prep(albedo, 0.0, 1.0)
        if normal is not None:
            host["normal"] = prep(normal, -1.0, 1.0)
        if self._torch is not None:
            dev = self._torch.device("cuda")
            imgs = {k: self._torch.from_numpy(v).to(dev) for k, v in host.items()}
            empty = self._torch.empty_like
        else:
            imgs, empty = host, np.empty_like
        for aux in ("albedo", "normal"):
            if aux in imgs:
                clean = empty(imgs[aux])
                self._run(aux, {aux: imgs[aux], o.OIDN_IMAGE_OUTPUT: clean}, False, False)
                imgs[aux] = clean
        out = empty(imgs["color"])
        self._run("+".join(sorted(imgs)), {**imgs, o.OIDN_IMAGE_OUTPUT: out}, True, len(imgs) > 1)
        if self._torch is not None:
            self._torch.cuda.synchronize()
            out = out.cpu().numpy()
        return np.maximum(out, 0.0)

    def close(self) -> None:
        for flt in self._filters.values():
            flt.release()
        self._filters = {}
        self.device.release()


def denoise(color: np.ndarray, albedo: Optional[np.ndarray] = None,
            normal: Optional[np.ndarray] = None, *, arch: Optional[str] = None) -> np.ndarray:
    """One image through a :class:`Denoiser` made for it (use a Denoiser for frames)."""
    d = Denoiser(arch)
    try:
        return d(color, albedo, normal)
    finally:
        d.close()


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Root mean square difference of two images (same unit as they are)."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    return float(np.sqrt(np.mean(d * d)))

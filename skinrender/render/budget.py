"""Size before work: the memory a rendered sequence needs, estimated and checked before anything is rendered or
written.

:func:`sequence_bytes` adds, for a film of ``W x H`` pixels rendered with ``spp`` samples per pixel
(float32 = 4 bytes throughout; Mitsuba 3's LLVM and CUDA variants and numpy hold single-precision images):

* **film**, :data:`FILM_BYTES_PER_PIXEL` per pixel for each render: the primal and the forward derivative
  (``prb_fwd``), each an ``ImageBlock`` of R, G, B, alpha and weight plus the developed R, G, B, A image
  (2 x (5 + 4) channels);
* **AOVs**, :data:`AOV_BYTES_PER_PIXEL`: the primary-ray ``SurfaceInteraction3f`` at every pixel centre (about
  48 single-precision fields: position, normals, shading frame, uv and their derivatives, wavelengths, ids) and
  the six channels kept (``uv.U``, ``uv.V``, ``skin_mask``, ``perfusion``, ``blood0``, ``dblood_dp``);
* **per-frame buffers**, :data:`FRAME_BYTES_PER_PIXEL` per pixel, plus :data:`ANCHOR_BYTES_PER_PIXEL` per fast-mode
  anchor (its primal and derivative, RGB): the frame's RGB image, its synthesis temporaries and the channels handed
  to the EXR writer (R, G, B and the AOVs);
* **samples in flight**, :data:`BYTES_PER_SAMPLE` for each of the ``W x H x spp`` samples of one pass: Mitsuba 3
  seeds one independent sampler state per sample (``sampler.seed(seed, wavefront_size)``; PCG32: two 64-bit words).

:func:`check_sequence_size` refuses a request above the memory the machine has available now
(``MemAvailable`` of ``/proc/meminfo``, else ``os.sysconf`` physical pages) and one whose samples exceed the
2^32 that one Mitsuba 3 render pass accepts (``mitsuba.ad.integrators.common.ADIntegrator.prepare``).
"""

from __future__ import annotations

import os

from skinrender.errors import SkinrenderError

__all__ = ["FILM_BYTES_PER_PIXEL", "AOV_BYTES_PER_PIXEL", "FRAME_BYTES_PER_PIXEL", "ANCHOR_BYTES_PER_PIXEL",
           "BYTES_PER_SAMPLE", "MAX_SAMPLES_PER_PASS", "sequence_bytes", "available_memory_bytes",
           "check_sequence_size"]

_F32 = 4
#: Film of one render: primal + forward derivative, each ImageBlock (R, G, B, A, W) + developed RGBA.
FILM_BYTES_PER_PIXEL = 2 * (5 + 4) * _F32
#: Pixel-centre surface interactions (~48 float32 fields) and the six AOV channels kept.
AOV_BYTES_PER_PIXEL = (48 + 6) * _F32
#: One frame: RGB image, RGB synthesis temporaries, and the nine channels written (R, G, B + six AOVs).
FRAME_BYTES_PER_PIXEL = (3 + 3 + 9) * _F32
#: One fast-mode anchor: its primal and derivative images, RGB each.
ANCHOR_BYTES_PER_PIXEL = 2 * 3 * _F32
#: One sample in flight: a PCG32 sampler state (64-bit state and increment).
BYTES_PER_SAMPLE = 16
#: Samples one Mitsuba 3 render pass accepts (ADIntegrator.prepare raises above 2^32).
MAX_SAMPLES_PER_PASS = 2 ** 32


def sequence_bytes(width: int, height: int, spp: int, n_anchors: int = 1) -> int:
    """Estimated peak memory, in bytes, of rendering a ``width x height`` sequence at ``spp`` (module docstring).

    >>> sequence_bytes(320, 240, 64) // 2 ** 20
    102
    """
    pixels = int(width) * int(height)
    per_pixel = FILM_BYTES_PER_PIXEL + AOV_BYTES_PER_PIXEL + FRAME_BYTES_PER_PIXEL + n_anchors * ANCHOR_BYTES_PER_PIXEL
    return pixels * per_pixel + pixels * int(spp) * BYTES_PER_SAMPLE


def available_memory_bytes() -> int | None:
    """Memory available to a new allocation now: ``MemAvailable`` (Linux), else free physical pages; None if
    neither can be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def check_sequence_size(width: int, height: int, spp: int, n_anchors: int = 1, *, available: int | None = None) -> int:
    """Refuse a sequence whose estimate (:func:`sequence_bytes`) exceeds the available memory (``available``, default
    :func:`available_memory_bytes`) or whose samples exceed :data:`MAX_SAMPLES_PER_PASS`; return the estimate."""
    need = sequence_bytes(width, height, spp, n_anchors)
    have = available_memory_bytes() if available is None else int(available)
    if have is not None and need > have:
        raise SkinrenderError(
            f"rendering {width}x{height} pixels at {spp} spp needs about {need / 2 ** 30:.3g} GiB of memory, more "
            f"than the {have / 2 ** 30:.3g} GiB available; lower --resolution or --spp")
    samples = int(width) * int(height) * int(spp)
    if samples > MAX_SAMPLES_PER_PASS:
        raise SkinrenderError(
            f"{width}x{height} pixels at {spp} spp are {samples} samples, more than the 2^32 one Mitsuba render pass "
            f"takes; lower --resolution or --spp")
    return need

"""Skin optics (numpy only; no Mitsuba import).

- :mod:`~skinrender.optics.chromophores`: cited absorption/scattering spectra (hemoglobin, melanin,
  tissue baseline, reduced scattering), units in names.
- :mod:`~skinrender.optics.adding_doubling`: vectorised adding-doubling for stacks of slabs
  (Prahl's method, built on ``iadpython``'s quadrature, redistribution and boundary routines).
- :mod:`~skinrender.optics.layers`: the two-layer skin model and :func:`skin_reflectance`.
- :mod:`~skinrender.optics.lut`: the cached reflectance table :class:`SkinLUT` used by the renderer
  and by the colour-weight analysis (``skinrender build-lut``).
"""

from skinrender.optics.layers import (DEFAULT_BLOOD_FRACTION, DEFAULT_SO2, FITZPATRICK_MELANIN, SkinLayerModel, skin_reflectance,
                     skin_rt)
from skinrender.optics.lut import SkinLUT, build_lut, default_lut_path, load_lut

__all__ = ["SkinLUT", "build_lut", "load_lut", "default_lut_path", "skin_reflectance", "skin_rt",
           "SkinLayerModel", "FITZPATRICK_MELANIN", "DEFAULT_BLOOD_FRACTION", "DEFAULT_SO2"]

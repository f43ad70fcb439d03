"""Physical rendering in Mitsuba 3: variant and libLLVM selection, the layered-skin BSDF, scenes and EXR sequences (the only package that imports mitsuba/drjit, and only when a render starts)."""

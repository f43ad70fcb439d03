"""The physical pulse parameters a render used, read back from the loaded scene's skin BSDFs, with their source.

For every ``skin`` BSDF of a scene (a traversed ``<prefix>.pulse`` key next to a ``<prefix>.amplitude`` key; the
prefix is the BSDF's id, or its place in a parent such as ``face.bsdf_1`` in a ``blendbsdf``) the values the BSDF
holds are read from ``mi.traverse(scene)``; the record names each BSDF by its own id (``face_skin``):

* ``amplitude``: relative blood change per unit pulse (default ``skinrender.physio.blood.DEFAULT_AMPLITUDE``);
* ``so2_arterial``: oxygen saturation of the pulsatile blood (default ``physio.blood.DEFAULT_SO2_ARTERIAL``);
* ``so2``: saturation of the baseline dermal blood (default ``skinrender.optics.layers.DEFAULT_SO2``);
* ``blood``: baseline dermal blood volume fraction (default ``optics.layers.DEFAULT_BLOOD_FRACTION``).

A chromophore given as a map (a bitmap texture) has no single value: it is recorded with ``value`` None and
``map`` true.  Each entry names its ``source``:

* ``"default"``: the value equals the model default above (compared in float32, the BSDF's precision);
* ``"command line"``: otherwise, when the scene file feeds the property from a ``$parameter`` the caller set
  (``skinrender render --amplitude`` / ``--param``, or the values ``render-avatar`` takes from a bundle);
* ``"scene"``: otherwise (a literal in the scene file, its ``<default>`` value, or an in-memory scene's value).
"""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np

from skinrender.optics.layers import DEFAULT_BLOOD_FRACTION, DEFAULT_SO2
from skinrender.physio.blood import DEFAULT_AMPLITUDE, DEFAULT_SO2_ARTERIAL

__all__ = ["PULSE_MODEL_DEFAULTS", "SOURCES", "skin_bsdfs", "read_pulse_parameters", "parameter_source",
           "pulse_parameter_record"]

#: Property -> model default of the skin BSDF's pulse parameters (module docstring for the owners).
PULSE_MODEL_DEFAULTS = {"amplitude": DEFAULT_AMPLITUDE, "so2_arterial": DEFAULT_SO2_ARTERIAL, "so2": DEFAULT_SO2,
                        "blood": DEFAULT_BLOOD_FRACTION}

#: The sources an entry may name.
SOURCES = ("default", "scene", "command line")

#: Properties that are plain floats of the BSDF; the others are textures (``<key>.value`` when uniform).
_FLOAT_PROPERTIES = ("amplitude", "so2_arterial")


def skin_bsdfs(params) -> dict[str, str]:
    """``{BSDF id: parameter-key prefix}`` of the skin BSDFs in traversed scene parameters, sorted by id.

    The id is the one of the object that owns ``<prefix>.pulse`` (``SceneParameters.properties`` holds
    ``(value, type, object, flags)`` per key); an object without an id is named by its prefix."""
    keys = set(params.keys())
    prefixes = (k.rsplit(".", 1)[0] for k in keys if k.endswith(".pulse"))
    found = {}
    for prefix in (p for p in prefixes if f"{p}.amplitude" in keys):
        found[params.properties[f"{prefix}.pulse"][2].id() or prefix] = prefix
    return dict(sorted(found.items()))


def _scalar(value) -> float:
    """A one-element Dr.Jit array (or number) as the shortest decimal that round-trips its float32 value."""
    return float(str(np.float32(np.asarray(value, np.float64).ravel()[0])))


def read_pulse_parameters(params, prefix: str) -> dict[str, float | None]:
    """``{property: value}`` the skin BSDF at parameter-key ``prefix`` holds (None for a map), properties as
    :data:`PULSE_MODEL_DEFAULTS`."""
    out: dict[str, float | None] = {}
    for name in PULSE_MODEL_DEFAULTS:
        key = f"{prefix}.{name}" if name in _FLOAT_PROPERTIES else f"{prefix}.{name}.value"
        out[name] = _scalar(params[key]) if key in params else None
    return out


def parameter_source(name: str, value: float | None, variables: Iterable[str], caller_set: Iterable[str]) -> str:
    """Source of one value (module docstring): ``variables`` are the ``$parameters`` feeding the property.

    >>> parameter_source("amplitude", 0.01, ["amplitude"], ["amplitude"])
    'default'
    >>> parameter_source("amplitude", 0.02, ["amplitude"], ["amplitude"]), parameter_source("so2", 0.6, [], [])
    ('command line', 'scene')
    """
    if value is not None and np.float32(value) == np.float32(PULSE_MODEL_DEFAULTS[name]):
        return "default"
    if set(variables) & set(caller_set):
        return "command line"
    return "scene"


def pulse_parameter_record(params, property_variables: Mapping[str, Mapping[str, Iterable[str]]] | None = None,
                           caller_set: Iterable[str] = ()) -> dict[str, dict[str, dict]]:
    """``{bsdf id: {property: {"value", "source"[, "map"]}}}`` for every skin BSDF of traversed ``params``.

    ``property_variables``: :func:`skinrender.render.scene.skin_property_variables` of the scene file (None for
    an in-memory scene); ``caller_set``: the scene parameters the caller set.
    """
    caller_set = set(caller_set)
    record = {}
    for bsdf_id, prefix in skin_bsdfs(params).items():
        variables = (property_variables or {}).get(bsdf_id, {})
        entries = {}
        for name, value in read_pulse_parameters(params, prefix).items():
            entry = {"value": value, "source": parameter_source(name, value, variables.get(name, ()), caller_set)}
            if value is None:
                entry["map"] = True
            entries[name] = entry
        record[bsdf_id] = entries
    return record

"""Avatar bundles: a JSON file naming a scan's mesh, its sRGB texture and per-texel maps (numpy + trimesh).

The schema is ``assets_schema/avatar_bundle.schema.json`` (JSON Schema draft 2020-12).  Validation
(:func:`validate_bundle`) runs in two stages and reports **every** problem with its JSON path:

1. the schema, with ``jsonschema.Draft202012Validator`` (all errors, not just the first), each worded for
   people from the failed keyword (:func:`_schema_error_message`; no schema text in a message);
2. the content, when the schema passed:

   * every path stays inside the bundle's folder after resolving symlinks, and names a file;
   * the mesh loads with trimesh, is non-empty, has finite UVs, and no edge is shared by more than
     two faces (open boundaries are fine: scans are open surfaces); UVs outside [0, 1] are a warning;
   * the texture decodes, has 3 or 4 channels of 8 or 16 bits and sides of 16..16384 texels;
   * each map decodes to one finite channel in [0, 1], with the texture's size times ``2^k``,
     ``k in -4..2``, on both axes (``size == round(texture_size * 2^k)``).

A bundle is usable when no problem has severity ``error``; ``skinrender validate-asset`` exits 0
then, else 2.  A file that cannot be read or parsed (missing, a symlink loop, a name too long for the
file system, JSON nested too deeply or holding a number too long for Python) is one problem at ``$``,
never an exception; so is a content path that cannot be looked up (a NUL byte, a loop, a name too long).

>>> import json, tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "b.json").write_text(json.dumps({"schema_version": "1.0", "mesh": {"path": "../x.obj"}}))
>>> r = validate_bundle(d / "b.json")
>>> r.ok, sorted({p.json_path for p in r.problems})
(False, ['$', '$.mesh', '$.mesh.path'])
"""

from __future__ import annotations

import errno
import functools
import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skinrender.errors import SkinrenderError
from skinrender.io.images import read_grey_image, read_image_array
from skinrender.avatar.mesh import LENGTH_UNIT_M, MESH_SUFFIXES, MeshData, load_mesh

__all__ = ["SCHEMA_VERSION", "MAP_NAMES", "MAP_RATIO_EXPONENTS", "TEXTURE_SIDE_RANGE", "schema_path",
           "load_schema", "Problem", "Report", "Bundle", "validate_bundle", "validate_bundle_data",
           "load_bundle", "map_file_name", "holding_bundle_lock", "check_new_maps", "write_bundle_maps", "make_bundle", "read_texture",
           "read_map", "texture_from_mtl", "guess_length_unit"]

SCHEMA_VERSION = "1.0"
SCHEMA_FILE = "avatar_bundle.schema.json"
MAP_NAMES = ("melanin", "blood", "oxygenation", "perfusion", "skin_mask")
#: A map's sides are the texture's times 2**k for k in this range (1/16 .. 4).
MAP_RATIO_EXPONENTS = range(-4, 3)
#: Smallest and largest texture side in texels accepted as sane.
TEXTURE_SIDE_RANGE = (16, 16384)
TEXTURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")
MAP_SUFFIXES = (".exr", ".png")
#: Largest bundle file (bytes) read: a bundle is a few hundred bytes of JSON.
MAX_BUNDLE_BYTES = 1 << 20


def schema_path() -> Path:
    """The schema file, installed as package data: ``skinrender/data/schemas/`` (:mod:`skinrender.data`; a
    checkout's top-level ``assets_schema/`` links to that folder)."""
    from skinrender.data import SCHEMAS, data_path

    return data_path(SCHEMAS, SCHEMA_FILE)


@functools.lru_cache(maxsize=1)
def load_schema() -> dict:
    """The bundle JSON Schema as a dict (checked against the draft 2020-12 meta-schema)."""
    from jsonschema import Draft202012Validator

    schema = json.loads(schema_path().read_text())
    Draft202012Validator.check_schema(schema)
    return schema


@dataclass(frozen=True)
class Problem:
    """One finding: where (JSON path, e.g. ``$.maps.melanin.path``), what, and how bad."""

    json_path: str
    message: str
    severity: str = "error"   # "error" (bundle unusable) or "warning"

    def __str__(self) -> str:
        return f"{self.severity}: {self.json_path}: {self.message}"


@dataclass
class Report:
    """All problems found in a bundle; ``ok`` when none is an error."""

    path: str
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not any(p.severity == "error" for p in self.problems)

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "warning"]

    def add(self, json_path: str, message: str, severity: str = "error") -> None:
        self.problems.append(Problem(json_path, message, severity))

    def format(self) -> str:
        head = (f"{self.path}: usable" if self.ok else f"{self.path}: NOT usable") + \
            f" ({len(self.errors)} error(s), {len(self.warnings)} warning(s))"
        return "\n".join([head] + [f"  {p}" for p in self.problems])


# --------------------------------------------------------------------------- file readers

def read_texture(path: str | os.PathLike) -> np.ndarray:
    """Decode an sRGB texture to ``H x W x C`` (C = 3 or 4, RGB order) at its stored depth, uint8 or uint16
    (:func:`skinrender.io.images.read_image_array`).  Raises :class:`SkinrenderError` when unreadable."""
    return read_image_array(path, "texture")


def read_map(path: str | os.PathLike, channel: str | None = None) -> np.ndarray:
    """A map as float32 ``H x W``: an EXR channel (``channel``, else the only one, else ``Y``) or a
    greyscale 8/16-bit PNG scaled to [0, 1] (:func:`skinrender.io.images.read_grey_image`, colour refused)."""
    return read_grey_image(path, "map", channel=channel, luma=False)


# --------------------------------------------------------------------------- validation

def _quote(text: str, limit: int = 80) -> str:
    """``text`` quoted for a message (control characters escaped), shortened to about ``limit`` characters."""
    r = repr(str(text))
    return r if len(r) <= limit else r[: limit - 4] + "...'"


def _path_trouble(exc: BaseException) -> str:
    """Why a path cannot be looked up (a symlink loop, a name too long, a NUL byte, ...) and what to do."""
    code = getattr(exc, "errno", None)
    if code == errno.ELOOP or isinstance(exc, RuntimeError):   # Python 3.11's Path.resolve: RuntimeError for a loop
        return "a symbolic link in it points back to itself (a loop); replace the link by the file it should name"
    if code == errno.ENAMETOOLONG:
        return "a name in it is too long for the file system; rename the file with a shorter name"
    if isinstance(exc, ValueError):                              # "embedded null byte"
        return "it contains a NUL byte; rename the file without one"
    return f"{getattr(exc, 'strerror', None) or exc}; check the path and its permissions"


def _inside(folder: Path, rel: str) -> tuple[Path | None, str | None]:
    """Resolve ``rel`` against ``folder``; (path, None) when it stays inside and can be looked up, else (None, why)."""
    if any(ord(c) < 32 for c in rel):
        return None, (f"{_quote(rel)} contains a control character (a NUL byte, a tab or a line break); rename "
                      "the file without it and fix the path")
    if os.path.isabs(rel) or rel.startswith(("/", "\\")) or (len(rel) > 1 and rel[1] == ":"):
        return None, f"{_quote(rel)} is an absolute path; use a path relative to the bundle's folder"
    try:
        root = folder.resolve()
        p = (folder / rel).resolve()
        p.is_file()                     # raises for a name too long for the file system
    except (OSError, RuntimeError, ValueError) as exc:
        return None, f"{_quote(rel)} cannot be looked up: {_path_trouble(exc)}"
    if p != root and root not in p.parents:
        return None, (f"{_quote(rel)} resolves to '{p}', outside the bundle's folder '{root}' (a '..' or a "
                      "symlink leading out); put the file inside the folder")
    return p, None


def _check_map_size(shape, tex_shape) -> bool:
    h, w = shape
    th, tw = tex_shape
    for k in MAP_RATIO_EXPONENTS:
        f = 2.0 ** k
        if w == max(1, round(tw * f)) and h == max(1, round(th * f)):
            return True
    return False


#: How each rule of the schema's ``relative_path`` (``$defs``) is broken, by its ``pattern``.
_PATH_RULE_WORDS = {
    "^/": "is an absolute path",
    "^[A-Za-z]:": "starts with a drive letter",
    "\\\\": "contains a backslash (use '/' between folders)",
    "(^|/)\\.\\.(/|$)": "has a '..' component",
}

_JSON_TYPE_WORDS = {"object": "an object ({...})", "array": "a list ([...])", "string": "a string (text in quotes)",
                    "number": "a number", "integer": "a whole number", "boolean": "true or false", "null": "null"}


def _json_type(value) -> str:
    for name, kinds in (("boolean", bool), ("object", dict), ("array", list), ("string", str),
                        ("number", (int, float)), ("null", type(None))):
        if isinstance(value, kinds):
            return _JSON_TYPE_WORDS[name]
    return type(value).__name__


def _path_rule_message(value, rules: dict) -> str:
    """The words for a ``relative_path`` broken by ``value``: which of the ``anyOf`` patterns it matches."""
    broken = [_PATH_RULE_WORDS.get(r.get("pattern"), f"matches {r.get('pattern')!r}") for r in rules.get("anyOf", [])
              if isinstance(value, str) and "pattern" in r and re.search(r["pattern"], value)]
    return (f"path must stay inside the bundle folder (no '..', no absolute path, no drive letter, no backslash): "
            f"{_quote(value)} {' and '.join(broken) or 'breaks that rule'}; give it relative to the folder that "
            "holds the bundle file, with '/' between folders")


def _schema_error_message(error) -> str:
    """A sentence for people for one ``jsonschema.ValidationError`` of the bundle schema (no schema dump).

    The wording follows the failed keyword (``error.validator``): a broken ``relative_path`` says which path
    rule is broken, ``required``/``additionalProperties`` name the entries, ``enum``/``type``/``pattern`` say
    what is accepted; any other keyword falls back to jsonschema's own message, shortened.
    """
    kind, rule, value, schema = error.validator, error.validator_value, error.instance, error.schema
    if kind == "not" and schema == load_schema()["$defs"]["relative_path"]:
        return _path_rule_message(value, rule)
    if kind == "required" and isinstance(value, dict):
        missing = [k for k in rule if k not in value]
        one = len(missing) == 1
        return f"missing required entr{'y' if one else 'ies'} {', '.join(map(repr, missing))}; add {'it' if one else 'them'}"
    if kind == "additionalProperties" and isinstance(value, dict):
        known = sorted((schema.get("properties") or {}))
        extra = sorted(k for k in value if k not in known)
        return (f"unknown entr{'y' if len(extra) == 1 else 'ies'} {', '.join(_quote(k, 40) for k in extra)}; "
                f"check the spelling (allowed here: {', '.join(known)})")
    if kind == "enum":
        got = _quote(value) if isinstance(value, str) else _json_type(value)
        return f"{got} is not one of {', '.join(map(str, rule))}; choose one of those"
    if kind == "const":
        return f"must be {rule!r} (got {_quote(value) if isinstance(value, str) else _json_type(value)})"
    if kind == "type":
        wanted = " or ".join(_JSON_TYPE_WORDS.get(t, t) for t in ([rule] if isinstance(rule, str) else rule))
        return f"must be {wanted}, not {_json_type(value)}"
    if kind == "minLength":
        return "must not be empty" if rule == 1 else f"must have at least {rule} characters"
    if kind == "maxLength":
        return f"the text is {len(value)} characters long; at most {rule} are allowed: shorten it"
    if kind == "pattern" and list(error.absolute_path) == ["schema_version"]:
        return (f"{_quote(value)} is not a schema version this skinrender reads (1.x); write "
                f"\"schema_version\": \"{SCHEMA_VERSION}\" if the bundle follows this schema")
    if kind == "pattern":
        what = schema.get("description", f"text matching {rule!r}")
        return f"{_quote(value)} is not of the expected form: {what}"
    return " ".join(str(error.message).split())[:200]


def validate_bundle_data(data, folder: str | os.PathLike, report: Report | None = None,
                         *, check_content: bool = True) -> Report:
    """Validate a parsed bundle whose paths are relative to ``folder`` (see the module docstring)."""
    from jsonschema import Draft202012Validator

    folder = Path(folder)
    report = report or Report(str(folder))
    validator = Draft202012Validator(load_schema())
    try:
        errors = sorted(validator.iter_errors(data), key=lambda e: (list(map(str, e.absolute_path)), e.message))
    except RecursionError:
        report.add("$", "the bundle is nested too deeply to check; a bundle needs a few levels of objects: fix the file")
        return report
    seen = set()
    for e in errors:
        message = f"schema: {_schema_error_message(e)}"
        if (e.json_path, message) not in seen:     # one line per missing or unknown entry, not one per name
            seen.add((e.json_path, message))
            report.add(e.json_path, message)
    if errors or not check_content:
        return report
    _check_mesh(data, folder, report)
    tex_shape = _check_texture(data, folder, report)
    _check_maps(data, folder, report, tex_shape)
    return report


def _located_file(folder: Path, rel: str, json_path: str, what: str, report: Report) -> Path | None:
    """The file ``rel`` names inside the bundle folder, or None after reporting why it is not usable there."""
    path, why = _inside(folder, rel)
    if why:
        report.add(json_path, why)
        return None
    if not path.is_file():
        report.add(json_path, f"{what} '{rel}' not found in '{folder}'")
        return None
    return path


def _check_mesh(data: dict, folder: Path, report: Report) -> None:
    """Content checks of ``$.mesh`` (module docstring): inside the folder, a mesh suffix, loads with trimesh."""
    mesh_rel = data["mesh"]["path"]
    mesh_p = _located_file(folder, mesh_rel, "$.mesh.path", "mesh file", report)
    if mesh_p is not None:
        fmt = data["mesh"].get("format")
        suf = MESH_SUFFIXES.get(mesh_p.suffix.lower())
        if suf is None:
            report.add("$.mesh.path", f"'{mesh_rel}' is not an OBJ, PLY, glTF or GLB file (by its suffix)")
        elif fmt is not None and fmt != suf:
            report.add("$.mesh.format", f"format '{fmt}' contradicts the file suffix of '{mesh_rel}'")
        else:
            try:
                mesh = load_mesh(mesh_p, length_unit=data["mesh"]["length_unit"], up_axis=data["mesh"]["up_axis"])
                if mesh.info["uv_outside_unit_square"]:
                    report.add("$.mesh.path", f"{mesh.info['uv_outside_unit_square']} UV coordinates lie outside "
                               "[0, 1]; they wrap around the texture", "warning")
            except SkinrenderError as exc:
                report.add("$.mesh.path", str(exc))


def _check_texture(data: dict, folder: Path, report: Report) -> tuple[int, int] | None:
    """Content checks of ``$.texture`` (module docstring); returns the texture's ``(H, W)`` when it is usable."""
    tex_shape = None
    tex_rel = data["texture"]["path"]
    tex_p = _located_file(folder, tex_rel, "$.texture.path", "texture file", report)
    if tex_p is not None and tex_p.suffix.lower() not in TEXTURE_SUFFIXES:
        report.add("$.texture.path", f"texture '{tex_rel}' must be PNG, JPEG or TIFF")
    elif tex_p is not None:
        try:
            img = read_texture(tex_p)
            lo, hi = TEXTURE_SIDE_RANGE
            if img.ndim != 3 or img.shape[2] not in (3, 4):
                report.add("$.texture.path", f"texture '{tex_rel}' has {1 if img.ndim == 2 else img.shape[2]} "
                           "channel(s); an sRGB colour texture needs 3 (RGB) or 4 (RGBA)")
            elif img.dtype not in (np.uint8, np.uint16):
                report.add("$.texture.path", f"texture '{tex_rel}' has {img.dtype} samples; use 8 or 16 bits")
            elif min(img.shape[:2]) < lo or max(img.shape[:2]) > hi:
                report.add("$.texture.path", f"texture '{tex_rel}' is {img.shape[1]}x{img.shape[0]}; each side must "
                           f"be {lo}..{hi} texels")
            else:
                tex_shape = img.shape[:2]
        except SkinrenderError as exc:
            report.add("$.texture.path", str(exc))
    ill = data["texture"].get("capture_illuminant")
    if ill is not None:
        from skinrender.colorimetry import illuminant_name

        try:
            illuminant_name(ill)
        except SkinrenderError as exc:
            report.add("$.texture.capture_illuminant", str(exc))
    return tex_shape


def _check_maps(data: dict, folder: Path, report: Report, tex_shape: tuple[int, int] | None) -> None:
    """Content checks of ``$.maps`` (module docstring); map sizes only when the texture's is known."""
    for name, spec in (data.get("maps") or {}).items():
        jp = f"$.maps.{name}"
        p, why = _inside(folder, spec["path"])
        if why:
            report.add(jp + ".path", why)
            continue
        if not p.is_file():
            report.add(jp + ".path", f"map file '{spec['path']}' not found in '{folder}'")
            continue
        if p.suffix.lower() not in MAP_SUFFIXES:
            report.add(jp + ".path", f"map '{spec['path']}' must be EXR or PNG")
            continue
        try:
            arr = read_map(p, spec.get("channel"))
        except SkinrenderError as exc:
            report.add(jp, str(exc))
            continue
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        if bad:
            report.add(jp, f"map '{spec['path']}' has {bad} NaN or infinite value(s); regenerate it "
                       "(`skinrender avatar-maps --overwrite`)")
        elif arr.size and (arr.min() < 0 or arr.max() > 1):
            report.add(jp, f"map '{spec['path']}' has values in [{arr.min():.4g}, {arr.max():.4g}]; "
                       f"{name} must lie in [0, 1]")
        if tex_shape is not None and not _check_map_size(arr.shape, tex_shape):
            report.add(jp, f"map '{spec['path']}' is {arr.shape[1]}x{arr.shape[0]} but the texture is "
                       f"{tex_shape[1]}x{tex_shape[0]}; a map must be the texture's size times 2^k, k = -4..2")


def validate_bundle(path: str | os.PathLike) -> Report:
    """Validate the bundle file ``path``; returns a :class:`Report` (never raises for bad content)."""
    return _validated(path)[0]


def _validated(path: str | os.PathLike) -> tuple[Report, object]:
    """The :class:`Report` of the bundle file ``path`` and the content it judged (read once, so that what is
    loaded is what was checked, even if the file changes meanwhile)."""
    p = Path(path)
    report = Report(str(path))
    data, why = _read_bundle_json(p)
    if why:
        report.add("$", why)
        return report, None
    return validate_bundle_data(data, p.parent, report), data


def _read_bundle_json(p: Path) -> tuple[object, str | None]:
    """``(parsed JSON, None)``, or ``(None, why)`` for a file that cannot be looked up, read or parsed, or is
    larger than :data:`MAX_BUNDLE_BYTES`."""
    try:
        if p.exists() and not p.is_dir() and not p.is_file():       # opening a pipe would wait for a writer
            return None, "it is not a regular file (a pipe or a device); give the bundle's .json file"
        with p.open("rb") as fh:
            raw = fh.read(MAX_BUNDLE_BYTES + 1)
    except FileNotFoundError:
        return None, "the file does not exist; check the path"
    except IsADirectoryError:
        return None, "it is a folder; give the bundle's .json file"
    except (OSError, RuntimeError, ValueError) as exc:
        return None, f"the file cannot be read: {_path_trouble(exc)}"
    if len(raw) > MAX_BUNDLE_BYTES:
        return None, (f"the file is larger than {MAX_BUNDLE_BYTES >> 20} MiB; a bundle is a small JSON file "
                      "naming its mesh, texture and maps: give the bundle's .json file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, f"not UTF-8 text (byte {exc.start}); save the bundle as UTF-8 JSON"
    try:
        return json.loads(text), None
    except json.JSONDecodeError as exc:
        return None, f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}; fix the file"
    except RecursionError:
        return None, (f"the JSON is nested too deeply to read (lists or objects inside each other about "
                      f"{sys.getrecursionlimit()} levels or more); a bundle needs a few levels: fix the file")
    except ValueError:       # int() refuses numbers over sys.get_int_max_str_digits() digits (CVE-2020-10735)
        return None, (f"the JSON holds a number with more than {sys.get_int_max_str_digits()} digits, which "
                      "no bundle entry needs; fix the file")


# --------------------------------------------------------------------------- loaded bundle

@dataclass
class Bundle:
    """A validated bundle: resolved paths and the settings a renderer needs."""

    path: Path                 # the bundle JSON
    data: dict                 # its parsed content
    mesh_path: Path
    texture_path: Path
    map_paths: dict            # name -> (Path, channel or None)
    length_unit: str
    up_axis: str
    capture_illuminant: str
    fitzpatrick_type: str | None
    warnings: list = field(default_factory=list)

    @property
    def folder(self) -> Path:
        return self.path.parent

    @property
    def metres_per_unit(self) -> float:
        return LENGTH_UNIT_M[self.length_unit]

    def load_mesh(self) -> MeshData:
        """The mesh in metres, +Y up, seams kept (:func:`skinrender.avatar.mesh.load_mesh`)."""
        return load_mesh(self.mesh_path, length_unit=self.length_unit, up_axis=self.up_axis)

    def load_texture(self) -> np.ndarray:
        """The colour texture, ``H x W x 3`` uint8/uint16 sRGB-encoded (alpha dropped); row 0 = top = v 1."""
        return read_texture(self.texture_path)[..., :3]

    def load_map(self, name: str) -> np.ndarray | None:
        """Map ``name`` as float32 ``H x W`` (row 0 = top, like the texture), or None when absent."""
        if name not in MAP_NAMES:
            raise SkinrenderError(f"unknown map '{name}'; bundles have {', '.join(MAP_NAMES)}")
        if name not in self.map_paths:
            return None
        p, ch = self.map_paths[name]
        return read_map(p, ch)


def load_bundle(path: str | os.PathLike) -> Bundle:
    """Validate and load a bundle; raises :class:`SkinrenderError` listing every error."""
    report, data = _validated(path)
    if not report.ok:
        raise SkinrenderError(f"avatar bundle '{path}' is not usable: " + "; ".join(map(str, report.errors)) +
                              "; fix these (run `skinrender validate-asset` to check again)")
    p = Path(path)
    folder = p.parent
    maps = {n: ((folder / s["path"]).resolve(), s.get("channel")) for n, s in (data.get("maps") or {}).items()}
    return Bundle(p, data, (folder / data["mesh"]["path"]).resolve(), (folder / data["texture"]["path"]).resolve(),
                  maps, data["mesh"]["length_unit"], data["mesh"]["up_axis"],
                  data["texture"].get("capture_illuminant", "D65"), data.get("fitzpatrick_type"),
                  report.warnings)


# --------------------------------------------------------------------------- map outputs

def map_file_name(bundle: Bundle, name: str) -> str:
    """File name of the map ``name`` written next to a bundle: ``<bundle stem>.<name>.exr``."""
    if name not in MAP_NAMES:
        raise SkinrenderError(f"unknown map '{name}'; bundles have {', '.join(MAP_NAMES)}")
    return f"{bundle.path.stem}.{name}.exr"


def holding_bundle_lock(fn):
    """Decorator: run ``fn(bundle, ...)`` (a bundle path or :class:`Bundle`) holding the output lock of the bundle
    file, which it rewrites (:func:`skinrender.io.outputs.output_lock`: a second run on it fails at once)."""
    @functools.wraps(fn)
    def locked(bundle, *args, **kwargs):
        from skinrender.io.outputs import output_lock

        with output_lock(bundle.path if isinstance(bundle, Bundle) else Path(bundle)):
            return fn(bundle, *args, **kwargs)
    return locked


def check_new_maps(bundle: Bundle, names, *, overwrite: bool = False) -> dict[str, Path]:
    """The files the maps ``names`` will be written to (:func:`map_file_name`, in the bundle's folder).

    Raises :class:`SkinrenderError` when one of them exists already, as a file or as a ``$.maps``
    entry of the bundle, unless ``overwrite``.  A map file that skinrender wrote but the bundle does not name
    (a run that failed between the file and the bundle, :func:`write_bundle_maps`) does not block a rerun.
    Call it before the work that makes the maps.
    """
    from skinrender.io.outputs import owned_by_skinrender

    targets = {}
    for name in names:
        p = bundle.folder / map_file_name(bundle, name)
        named = name in (bundle.data.get("maps") or {})
        orphan = not named and owned_by_skinrender(p)
        if not overwrite and (named or (p.exists() and not orphan)):
            raise SkinrenderError(f"map '{name}' already exists ({p.name} or $.maps.{name}); pass --overwrite "
                                  "to replace it")
        targets[name] = p
    return targets


def write_bundle_maps(bundle: Bundle, maps: dict, attrs: dict, provenance_key: str,
                      provenance: dict) -> dict[str, Path]:
    """Write maps next to a bundle and reference them from it; returns ``{name: path}``.

    Each ``maps[name]`` (H, W) is written as the one-channel (``Y``) EXR :func:`map_file_name` with the
    header attributes ``attrs[name]``.  Then the bundle JSON, read again from disk, gets
    ``$.maps.<name> = {"path": <file name>, "channel": "Y"}`` for each map and
    ``$.provenance.<provenance_key> = provenance``, and is rewritten atomically
    (:func:`skinrender.io.atomic.write_json_atomic`), so it never names a map file that is not written.
    Every map is written under a temporary name first and all are renamed together with the bundle's rewrite
    (Ctrl-C waits for the renames), so a failed write leaves no map file behind; each map is recorded as
    skinrender's (:func:`skinrender.io.outputs.record_output`), and so is the bundle when skinrender wrote it.
    Existing files are replaced: check first with :func:`check_new_maps`.
    """
    from skinrender import interrupts
    from skinrender.io.atomic import temporary_name, write_json_atomic
    from skinrender.io.exr import write_exr
    from skinrender.io.outputs import owned_by_skinrender, record_output

    files = {name: bundle.folder / map_file_name(bundle, name) for name in maps}
    tmps = {name: temporary_name(p) for name, p in files.items()}
    try:
        for name, values in maps.items():
            write_exr(tmps[name], {"Y": values}, attrs[name])
        data = json.loads(bundle.path.read_text(encoding="utf-8"))
        data["maps"] = {**data.get("maps", {}), **{n: {"path": p.name, "channel": "Y"} for n, p in files.items()}}
        data["provenance"] = {**data.get("provenance", {}), provenance_key: dict(provenance)}
        bundle_ours = owned_by_skinrender(bundle.path)
        with interrupts.deferred():
            for name, p in files.items():
                os.replace(tmps[name], p)
                record_output(p)
            write_json_atomic(bundle.path, data)
            if bundle_ours:
                record_output(bundle.path)
    finally:
        for t in tmps.values():
            t.unlink(missing_ok=True)
    return files


# --------------------------------------------------------------------------- make-bundle

def texture_from_mtl(obj_path: str | os.PathLike) -> Path | None:
    """The ``map_Kd`` image of the first material library an OBJ names (``mtllib``), or None.

    Wavefront MTL: ``map_Kd [options] filename``; the file name is the last token, relative to the
    MTL's folder.
    """
    obj_path = Path(obj_path)
    with open(obj_path, "r", encoding="utf-8", errors="replace") as fh:
        libs = [line.split(None, 1)[1].strip() for line in fh if line.startswith("mtllib") and len(line.split()) > 1]
    for lib in libs:
        mtl = obj_path.parent / lib
        if not mtl.is_file():
            continue
        for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
            tok = line.strip().split()
            if tok and tok[0].lower() == "map_kd" and len(tok) > 1:
                return mtl.parent / tok[-1]
    return None


def guess_length_unit(extent: float) -> str:
    """The unit in which a head-and-shoulders scan's largest extent is closest (in log) to 0.3 m."""
    return min(LENGTH_UNIT_M, key=lambda u: abs(np.log(max(extent, 1e-12) * LENGTH_UNIT_M[u] / 0.3)))


def make_bundle(mesh: str | os.PathLike, texture: str | os.PathLike | None = None,
                out: str | os.PathLike | None = None, *, overwrite: bool = False, length_unit: str | None = None,
                up_axis: str = "+Y", licence: str | None = None, attribution: str | None = None,
                fitzpatrick_type: str | None = None, capture_illuminant: str | None = None,
                name: str | None = None) -> Path:
    """Write a bundle for a bare scan; returns its path.

    ``out`` defaults to ``<mesh folder>/<mesh stem>.avatar.json``; the mesh and texture must lie in
    ``out``'s folder or below it.  ``texture`` defaults to the OBJ's MTL ``map_Kd``.  ``length_unit``
    defaults to :func:`guess_length_unit` of the mesh's largest extent (recorded under
    ``provenance.make_bundle``).  The bundle is validated before it is written; an existing ``out``
    is replaced only with ``overwrite``.
    """
    from skinrender.io.atomic import write_json_atomic
    from skinrender.io.outputs import output_lock, prepare_output, record_output
    from skinrender.avatar.mesh import load_trimesh

    mesh = Path(mesh)
    if not mesh.is_file():
        raise SkinrenderError(f"mesh '{mesh}' not found; check the path")
    out = _bundle_output(mesh, out)
    prepare_output(out, overwrite=overwrite, inputs=[mesh], what="bundle")   # the output policy, skinrender.io.outputs
    prov = {}
    if length_unit is None:       # loads the mesh: an unreadable one is reported before the texture is looked for
        tm = load_trimesh(mesh)
        extent = float(np.max(tm.extents)) if len(tm.vertices) else 0.0
        length_unit = guess_length_unit(extent)
        prov["length_unit"] = (f"guessed: largest extent {extent:.4g} units reads as {extent * LENGTH_UNIT_M[length_unit]:.3g} m "
                               f"in '{length_unit}'; set it with --length-unit if wrong")
    if texture is None:
        texture = texture_from_mtl(mesh) if mesh.suffix.lower() == ".obj" else None
        if texture is None:
            raise SkinrenderError(f"no texture given and none found in '{mesh}''s material file; pass --texture")
    texture = Path(texture)
    folder = out.parent.resolve()

    def rel(p: Path, what: str) -> str:
        r = os.path.relpath(p.resolve(), folder)
        if r.startswith("..") or os.path.isabs(r):
            raise SkinrenderError(f"the {what} '{p}' is outside the bundle's folder '{folder}'; write the bundle "
                                  "next to the scan (the default) or copy the scan's files into its folder")
        return Path(r).as_posix()

    data = {"schema_version": SCHEMA_VERSION, "name": name or mesh.stem,
            "mesh": {"path": rel(mesh, "mesh"), "length_unit": length_unit, "up_axis": up_axis},
            "texture": {"path": rel(texture, "texture"), "color_space": "sRGB",
                        "capture_illuminant": capture_illuminant or "D65"}}
    if fitzpatrick_type:
        data["fitzpatrick_type"] = fitzpatrick_type
    if licence:
        data["licence"] = licence
    if attribution:
        data["attribution"] = attribution
    if prov:
        data["provenance"] = {"make_bundle": prov}
    report = validate_bundle_data(data, folder, Report(str(out)))
    if not report.ok:
        raise SkinrenderError(f"the bundle for '{mesh}' would not be usable: " + "; ".join(map(str, report.errors)))
    with output_lock(out):
        prepare_output(out, overwrite=overwrite, inputs=[mesh], what="bundle")      # again, under the lock
        write_json_atomic(out, data)
        record_output(out)
    return out


def _bundle_output(mesh: Path, out: str | os.PathLike | None) -> Path:
    """The bundle file to write: ``out``, or ``<mesh folder>/<mesh stem>.avatar.json``; a folder or a name
    without ``.json`` is refused (the bundle is one JSON file next to the scan)."""
    if out is None:
        return mesh.parent / f"{mesh.stem}.avatar.json"
    text = os.fspath(out)
    p = Path(text)
    if text.endswith(("/", os.sep)) or p.is_dir():
        raise SkinrenderError(f"-o '{text}' is a folder; give the bundle's file name, e.g. "
                              f"'{p / (mesh.stem + '.avatar.json')}' (it must lie where the mesh and texture are "
                              "or above them)")
    if p.suffix.lower() != ".json":
        raise SkinrenderError(f"-o '{text}': a bundle is a JSON file; give a name ending in .json, e.g. "
                              f"'{p.with_suffix('.avatar.json').name}'")
    return p

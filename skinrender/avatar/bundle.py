"""Avatar bundles: a JSON file naming a scan's mesh, its sRGB texture and per-texel maps (numpy + trimesh).

The schema is ``assets_schema/avatar_bundle.schema.json`` (JSON Schema draft 2020-12).  Validation
(:func:`validate_bundle`) runs in two stages and reports **every** problem with its JSON path:

1. the schema, with ``jsonschema.Draft202012Validator`` (all errors, not just the first);
2. the content, when the schema passed:

   * every path stays inside the bundle's folder after resolving symlinks, and names a file;
   * the mesh loads with trimesh, is non-empty, has finite UVs, and no edge is shared by more than
     two faces (open boundaries are fine: scans are open surfaces); UVs outside [0, 1] are a warning;
   * the texture decodes, has 3 or 4 channels of 8 or 16 bits and sides of 16..16384 texels;
   * each map decodes to one finite channel in [0, 1], with the texture's size times ``2^k``,
     ``k in -4..2``, on both axes (``size == round(texture_size * 2^k)``).

A bundle is usable when no problem has severity ``error``; ``skinrender validate-asset`` exits 0
then, else 2.

>>> import json, tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "b.json").write_text(json.dumps({"schema_version": "1.0", "mesh": {"path": "../x.obj"}}))
>>> r = validate_bundle(d / "b.json")
>>> r.ok, sorted({p.json_path for p in r.problems})
(False, ['$', '$.mesh', '$.mesh.path'])
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skinrender.errors import SkinrenderError
from skinrender.avatar.mesh import LENGTH_UNIT_M, MESH_SUFFIXES, MeshData, load_mesh

__all__ = ["SCHEMA_VERSION", "MAP_NAMES", "MAP_RATIO_EXPONENTS", "TEXTURE_SIDE_RANGE", "schema_path",
           "load_schema", "Problem", "Report", "Bundle", "validate_bundle", "validate_bundle_data",
           "load_bundle", "make_bundle", "read_texture", "read_map", "texture_from_mtl", "guess_length_unit"]

SCHEMA_VERSION = "1.0"
SCHEMA_FILE = "avatar_bundle.schema.json"
MAP_NAMES = ("melanin", "blood", "oxygenation", "perfusion", "skin_mask")
#: A map's sides are the texture's times 2**k for k in this range (1/16 .. 4).
MAP_RATIO_EXPONENTS = range(-4, 3)
#: Smallest and largest texture side in texels accepted as sane.
TEXTURE_SIDE_RANGE = (16, 16384)
TEXTURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")
MAP_SUFFIXES = (".exr", ".png")


def schema_path() -> Path:
    """The schema file: ``assets_schema/`` of the source tree (two folders above this package), or a
    copy installed as package data in ``skinrender/data/`` or ``<site-packages>/assets_schema/``."""
    here = Path(__file__).resolve().parent
    for cand in (here.parents[1] / "assets_schema" / SCHEMA_FILE, here.parent / "data" / SCHEMA_FILE):
        if cand.is_file():
            return cand
    raise SkinrenderError(f"the avatar bundle schema {SCHEMA_FILE} is not installed with skinrender; "
                          "reinstall the package (pip install -e .)")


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
    """Decode an sRGB texture to ``H x W x C`` (C = 3 or 4, RGB order), uint8 or uint16 (OpenCV:
    Pillow would reduce 16-bit RGB to 8 bits).  Raises :class:`SkinrenderError` when unreadable."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise SkinrenderError(f"texture '{p}' not found")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SkinrenderError(f"could not decode texture '{p}'; use an 8- or 16-bit PNG, JPEG or TIFF")
    if img.ndim == 3 and img.shape[2] == 3:
        img = img[..., ::-1]
    elif img.ndim == 3 and img.shape[2] == 4:
        img = img[..., [2, 1, 0, 3]]
    return np.ascontiguousarray(img)


def read_map(path: str | os.PathLike, channel: str | None = None) -> np.ndarray:
    """A map as float32 ``H x W``: an EXR channel (``channel``, else the only one, else ``Y``) or a
    greyscale 8/16-bit PNG scaled to [0, 1]."""
    p = Path(path)
    if not p.is_file():
        raise SkinrenderError(f"map '{p}' not found")
    if p.suffix.lower() == ".exr":
        from skinrender.io.exr import read_exr

        chans, _ = read_exr(p)
        if channel is None:
            if len(chans) == 1:
                channel = next(iter(chans))
            elif "Y" in chans:
                channel = "Y"
            else:
                raise SkinrenderError(f"map '{p}' has channels {sorted(chans)}; name one with \"channel\"")
        if channel not in chans:
            raise SkinrenderError(f"map '{p}' has no channel '{channel}' (it has {sorted(chans)})")
        return np.asarray(chans[channel], dtype=np.float32)
    if p.suffix.lower() == ".png":
        import cv2

        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise SkinrenderError(f"could not decode map '{p}'")
        if img.ndim != 2:
            raise SkinrenderError(f"map '{p}' must be a one-channel (greyscale) PNG, it has {img.shape[2]} channels")
        scale = 65535.0 if img.dtype == np.uint16 else 255.0
        return (img.astype(np.float32) / scale).astype(np.float32)
    raise SkinrenderError(f"map '{p}' must be EXR or PNG")


# --------------------------------------------------------------------------- validation

def _inside(folder: Path, rel: str) -> tuple[Path | None, str | None]:
    """Resolve ``rel`` against ``folder``; (path, None) when it stays inside, else (None, why)."""
    if os.path.isabs(rel) or rel.startswith(("/", "\\")) or (len(rel) > 1 and rel[1] == ":"):
        return None, f"'{rel}' is an absolute path; use a path relative to the bundle's folder"
    root = folder.resolve()
    p = (folder / rel).resolve()
    if p != root and root not in p.parents:
        return None, (f"'{rel}' resolves to '{p}', outside the bundle's folder '{root}' (a '..' or a symlink "
                      "leading out); put the file inside the folder")
    return p, None


def _check_map_size(shape, tex_shape) -> bool:
    h, w = shape
    th, tw = tex_shape
    for k in MAP_RATIO_EXPONENTS:
        f = 2.0 ** k
        if w == max(1, round(tw * f)) and h == max(1, round(th * f)):
            return True
    return False


def validate_bundle_data(data, folder: str | os.PathLike, report: Report | None = None,
                         *, check_content: bool = True) -> Report:
    """Validate a parsed bundle whose paths are relative to ``folder`` (see the module docstring)."""
    from jsonschema import Draft202012Validator

    folder = Path(folder)
    report = report or Report(str(folder))
    validator = Draft202012Validator(load_schema())
    errors = sorted(validator.iter_errors(data), key=lambda e: (list(e.absolute_path), e.message))
    for e in errors:
        report.add(e.json_path, f"schema: {e.message}")
    if errors or not check_content:
        return report

    # --- mesh
    mesh_rel = data["mesh"]["path"]
    mesh_p, why = _inside(folder, mesh_rel)
    if why:
        report.add("$.mesh.path", why)
    elif not mesh_p.is_file():
        report.add("$.mesh.path", f"mesh file '{mesh_rel}' not found in '{folder}'")
    else:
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

    # --- texture
    tex_shape = None
    tex_rel = data["texture"]["path"]
    tex_p, why = _inside(folder, tex_rel)
    if why:
        report.add("$.texture.path", why)
    elif not tex_p.is_file():
        report.add("$.texture.path", f"texture file '{tex_rel}' not found in '{folder}'")
    elif tex_p.suffix.lower() not in TEXTURE_SUFFIXES:
        report.add("$.texture.path", f"texture '{tex_rel}' must be PNG, JPEG or TIFF")
    else:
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

    # --- maps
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
    return report


def validate_bundle(path: str | os.PathLike) -> Report:
    """Validate the bundle file ``path``; returns a :class:`Report` (never raises for bad content)."""
    p = Path(path)
    report = Report(str(p))
    if not p.is_file():
        report.add("$", f"bundle file '{p}' not found")
        return report
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        report.add("$", f"not valid JSON: {exc}")
        return report
    return validate_bundle_data(data, p.parent, report)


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
    report = validate_bundle(path)
    if not report.ok:
        raise SkinrenderError(f"avatar bundle '{path}' is not usable:\n" +
                              "\n".join(f"  {p}" for p in report.errors) +
                              "\nfix these (run `skinrender validate-asset` to check again)")
    p = Path(path)
    data = json.loads(p.read_text(encoding="utf-8"))
    folder = p.parent
    maps = {n: ((folder / s["path"]).resolve(), s.get("channel")) for n, s in (data.get("maps") or {}).items()}
    return Bundle(p, data, (folder / data["mesh"]["path"]).resolve(), (folder / data["texture"]["path"]).resolve(),
                  maps, data["mesh"]["length_unit"], data["mesh"]["up_axis"],
                  data["texture"].get("capture_illuminant", "D65"), data.get("fitzpatrick_type"),
                  report.warnings)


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
    from skinrender.io.atomic import check_output_path, write_json_atomic
    from skinrender.avatar.mesh import load_trimesh

    mesh = Path(mesh)
    if not mesh.is_file():
        raise SkinrenderError(f"mesh '{mesh}' not found")
    out = Path(out) if out is not None else mesh.parent / f"{mesh.stem}.avatar.json"
    check_output_path(out, overwrite)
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

    prov = {}
    if length_unit is None:
        tm = load_trimesh(mesh)
        extent = float(np.max(tm.extents)) if len(tm.vertices) else 0.0
        length_unit = guess_length_unit(extent)
        prov["length_unit"] = (f"guessed: largest extent {extent:.4g} units reads as {extent * LENGTH_UNIT_M[length_unit]:.3g} m "
                               f"in '{length_unit}'; set it with --length-unit if wrong")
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
        raise SkinrenderError(f"the bundle for '{mesh}' would not be usable:\n" +
                              "\n".join(f"  {p}" for p in report.errors))
    return write_json_atomic(out, data)

"""Avatar bundles: schema, content checks, every bad input, mesh loading (seams, units, up axis, Mitsuba)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import pytest

from skinrender.avatar.bundle import (SCHEMA_VERSION, guess_length_unit, load_bundle, load_schema, make_bundle,
                                      texture_from_mtl, validate_bundle)
from skinrender.avatar.mesh import (load_mesh, mesh_data_from_trimesh, non_manifold_edge_count, rasterise_uv,
                                    up_axis_rotation, uv_to_pixel)
from skinrender.errors import SkinrenderError

REPO = Path(__file__).resolve().parents[2]


def _skin_texture(h=64, w=64):
    """A smooth skin-coloured sRGB texture (8-bit)."""
    yy, xx = np.mgrid[:h, :w]
    base = np.array([205.0, 160.0, 130.0])
    img = base + 12 * np.sin(xx / 7.0)[..., None] * np.array([1.0, 0.8, 0.7]) + 6 * np.cos(yy / 5.0)[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def _write_png(path, img):
    import cv2

    arr = img[..., ::-1] if img.ndim == 3 else img
    assert cv2.imwrite(str(path), np.ascontiguousarray(arr))
    return path


def _sphere_obj(folder: Path, name="head", texture="albedo.png", radius_mm=120.0):
    """An icosphere with spherical UVs written as OBJ + MTL; faces across u = 0/1 get their own ``vt``
    records (u + 1 -> wraps), so the file has a real UV seam as scans do."""
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=2, radius=radius_mm)
    v = tm.vertices / radius_mm
    u = 0.5 + np.arctan2(v[:, 0], v[:, 2]) / (2 * np.pi)
    w = 0.5 + np.arcsin(np.clip(v[:, 1], -1, 1)) / np.pi
    vts = [(a, b) for a, b in zip(u, w)]
    lines = [f"mtllib {name}.mtl", "usemtl material_0"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in tm.vertices]
    faces = []
    for f in tm.faces:
        us = u[f]
        if us.max() - us.min() > 0.5:          # crosses the seam: shift the small u's by +1 (as a copy)
            idx = []
            for k in f:
                if u[k] < 0.5:
                    vts.append((u[k] + 1.0, w[k]))
                    idx.append(len(vts))
                else:
                    idx.append(k + 1)
            faces.append((f + 1, idx))
        else:
            faces.append((f + 1, f + 1))
    lines += [f"vt {a:.6f} {b:.6f}" for a, b in vts]
    lines += ["f " + " ".join(f"{p}/{t}" for p, t in zip(fp, ft)) for fp, ft in faces]
    obj = folder / f"{name}.obj"
    obj.write_text("\n".join(lines) + "\n")
    (folder / f"{name}.mtl").write_text(f"newmtl material_0\nKd 0.8 0.8 0.8\nmap_Kd {texture}\n")
    return obj


@pytest.fixture
def bundle(tmp_path):
    obj = _sphere_obj(tmp_path)
    _write_png(tmp_path / "albedo.png", _skin_texture())
    return make_bundle(obj, licence="CC0-1.0", attribution="test sphere")


def _edit(path: Path, fn):
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))
    return path


def _paths(report, severity="error"):
    return {p.json_path for p in report.problems if p.severity == severity}


# ----------------------------------------------------------------------------- schema

def test_schema_is_valid_draft_2020_12():
    from jsonschema import Draft202012Validator

    schema = load_schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    Draft202012Validator.check_schema(schema)


def test_valid_bundle_passes_and_loads(bundle):
    r = validate_bundle(bundle)
    assert r.ok, r.format()
    b = load_bundle(bundle)
    data = json.loads(bundle.read_text())
    assert data["schema_version"] == SCHEMA_VERSION
    assert data["mesh"]["length_unit"] == "mm"          # guessed from the 240-unit extent
    assert b.texture_path.name == "albedo.png"            # picked from the OBJ's MTL
    assert b.load_texture().shape == (64, 64, 3)
    assert b.load_map("melanin") is None


def test_schema_failures_report_every_error_with_its_path(bundle):
    def bad(d):
        d["mesh"]["up_axis"] = "up"
        d["mesh"]["length_unit"] = "furlong"
        d["fitzpatrick_type"] = "VII"
        d["colour"] = "extra"
        del d["texture"]
    r = validate_bundle(_edit(bundle, bad))
    assert not r.ok
    assert {"$.mesh.up_axis", "$.mesh.length_unit", "$.fitzpatrick_type", "$"} <= _paths(r)
    assert len(r.errors) >= 5  # missing texture + additional property + three enum errors


def test_not_json_and_missing_file(tmp_path):
    p = tmp_path / "b.json"
    p.write_text("{not json")
    assert not validate_bundle(p).ok and _paths(validate_bundle(p)) == {"$"}
    assert not validate_bundle(tmp_path / "nope.json").ok


@pytest.mark.parametrize("path", ["../head.obj", "/etc/passwd", "sub/../../head.obj", "C:/x.obj", "a\\b.obj"])
def test_paths_escaping_the_folder_fail_the_schema(bundle, path):
    r = validate_bundle(_edit(bundle, lambda d: d["mesh"].__setitem__("path", path)))
    assert "$.mesh.path" in _paths(r)


@pytest.mark.parametrize("path, words", [
    ("../head.obj", "has a '..' component"), ("/etc/passwd", "is an absolute path"),
    ("C:/x.obj", "starts with a drive letter"), ("a\\b.obj", "contains a backslash"),
])
def test_escaping_paths_are_worded_for_people(bundle, path, words):
    r = validate_bundle(_edit(bundle, lambda d: d["mesh"].__setitem__("path", path)))
    (p,) = [p for p in r.errors if p.json_path == "$.mesh.path"]
    assert p.message.startswith("schema: path must stay inside the bundle folder (no '..', no absolute path")
    assert words in p.message and "anyOf" not in p.message and "should not be valid" not in p.message


def test_every_schema_failure_is_a_sentence_without_schema_text(bundle):
    def bad(d):
        d.update(schema_version="2.0", name=5, colour="red", shade="x")
        d["mesh"]["length_unit"] = "furlong"
        del d["mesh"]["up_axis"], d["mesh"]["length_unit"]
        d["texture"]["color_space"] = "RGB"
        d["maps"] = {"blood": {"path": ""}}
    good = bundle.read_text()
    r = validate_bundle(_edit(bundle, bad))
    got = {p.json_path: p.message for p in r.errors}
    assert got["$.schema_version"] == ("schema: '2.0' is not a schema version this skinrender reads (1.x); write "
                                       f"\"schema_version\": \"{SCHEMA_VERSION}\" if the bundle follows this schema")
    assert got["$.name"] == "schema: must be a string (text in quotes), not a number"
    assert got["$.mesh"] == "schema: missing required entries 'length_unit', 'up_axis'; add them"
    assert [p.json_path for p in r.errors].count("$.mesh") == 1       # one line for both missing entries
    assert got["$"].startswith("schema: unknown entries 'colour', 'shade'; check the spelling (allowed here: ")
    assert got["$.texture.color_space"] == "schema: must be 'sRGB' (got 'RGB')"
    assert got["$.maps.blood.path"] == "schema: must not be empty"
    bundle.write_text(good)
    r = validate_bundle(_edit(bundle, lambda d: d["mesh"].__setitem__("up_axis", "up")))
    assert r.errors[0].message == "schema: 'up' is not one of +X, -X, +Y, -Y, +Z, -Z; choose one of those"
    bundle.write_text("[1, 2]")
    assert validate_bundle(bundle).errors[0].message == "schema: must be an object ({...}), not a list ([...])"


def test_bundle_files_that_cannot_be_read_are_reported_not_raised(tmp_path):
    loop = tmp_path / "loop.json"
    os.symlink(loop, loop)
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    (tmp_path / "big.json").write_text('{"format": ' + "9" * 5000 + "}")
    (tmp_path / "latin1.json").write_bytes(b'{"name": "\xe9"}')
    cases = {loop: "points back to itself (a loop)", tmp_path / ("x" * 300 + ".json"): "too long for the file system",
             tmp_path / "a\x00b.json": "NUL byte", tmp_path / "deep.json": "nested too deeply",
             tmp_path / "big.json": "more than 4300 digits", tmp_path: "it is a folder",
             tmp_path / "latin1.json": "not UTF-8", tmp_path / "none.json": "does not exist"}
    for path, words in cases.items():
        r = validate_bundle(path)
        assert not r.ok and _paths(r) == {"$"} and len(r.errors) == 1, (path, r.format())
        assert words in r.errors[0].message and "\n" not in r.errors[0].message, (path, r.errors[0].message)


@pytest.mark.parametrize("path, words", [("a\x00b.obj", "control character"), ("x" * 300 + ".obj", "too long"),
                                          ("loop.obj", "a loop")])
def test_content_paths_that_cannot_be_looked_up_are_reported(bundle, path, words):
    os.symlink(bundle.parent / "loop.obj", bundle.parent / "loop.obj")
    r = validate_bundle(_edit(bundle, lambda d: d["mesh"].__setitem__("path", path)))
    assert _paths(r) == {"$.mesh.path"} and words in r.errors[0].message, r.format()


def test_symlink_leading_out_of_the_folder_is_an_error(bundle, tmp_path_factory):
    outside = tmp_path_factory.mktemp("outside")
    _write_png(outside / "tex.png", _skin_texture())
    os.symlink(outside / "tex.png", bundle.parent / "link.png")
    r = validate_bundle(_edit(bundle, lambda d: d["texture"].__setitem__("path", "link.png")))
    assert _paths(r) == {"$.texture.path"}
    assert "outside the bundle's folder" in r.errors[0].message


def test_mesh_without_uvs(bundle):
    import trimesh

    trimesh.creation.box(extents=(100, 100, 100)).export(bundle.parent / "box.ply")
    r = validate_bundle(_edit(bundle, lambda d: d["mesh"].__setitem__("path", "box.ply")))
    assert _paths(r) == {"$.mesh.path"} and "UV" in r.errors[0].message


def test_missing_texture(bundle):
    (bundle.parent / "albedo.png").unlink()
    r = validate_bundle(bundle)
    assert _paths(r) == {"$.texture.path"} and "not found" in r.errors[0].message


def test_texture_of_the_wrong_size_or_channels(bundle):
    _write_png(bundle.parent / "albedo.png", _skin_texture(8, 8))
    r = validate_bundle(bundle)
    assert _paths(r) == {"$.texture.path"} and "16..16384" in r.errors[0].message
    _write_png(bundle.parent / "albedo.png", _skin_texture()[..., 0])
    r = validate_bundle(bundle)
    assert _paths(r) == {"$.texture.path"} and "channel" in r.errors[0].message


def test_map_size_must_match_the_texture_or_a_power_of_two(bundle):
    from skinrender.io.exr import write_exr

    write_exr(bundle.parent / "m.exr", {"Y": np.full((20, 30), 0.1, np.float32)})
    write_exr(bundle.parent / "half.exr", {"Y": np.full((32, 32), 0.1, np.float32)})
    r = validate_bundle(_edit(bundle, lambda d: d.__setitem__("maps", {"melanin": {"path": "m.exr"},
                                                                        "blood": {"path": "half.exr"}})))
    assert _paths(r) == {"$.maps.melanin"}
    assert "30x20" in r.errors[0].message


def test_nan_or_out_of_range_in_a_map(bundle):
    from skinrender.io.exr import write_exr

    a = np.full((64, 64), 0.02, np.float32)
    a[3, 4] = np.nan
    write_exr(bundle.parent / "b.exr", {"Y": a})
    write_exr(bundle.parent / "p.exr", {"Y": np.full((64, 64), 1.5, np.float32)})
    r = validate_bundle(_edit(bundle, lambda d: d.__setitem__("maps", {"blood": {"path": "b.exr"},
                                                                        "perfusion": {"path": "p.exr"}})))
    assert _paths(r) == {"$.maps.blood", "$.maps.perfusion"}
    assert any("NaN" in p.message for p in r.errors)
    with pytest.raises(SkinrenderError, match=r"\$\.maps\.blood"):
        load_bundle(bundle)


def test_non_manifold_and_empty_meshes(bundle):
    d = bundle.parent
    # three triangles on one edge (0-1): a fin, non-manifold
    d.joinpath("fin.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\n"
                                     "vt 0 0\nvt 1 0\nvt 0 1\nvt 0 0.5\nvt 0.5 0.5\n"
                                     "f 1/1 2/2 3/3\nf 2/2 1/1 4/4\nf 1/1 2/2 5/5\n")
    r = validate_bundle(_edit(bundle, lambda x: x["mesh"].__setitem__("path", "fin.obj")))
    assert _paths(r) == {"$.mesh.path"} and "non-manifold" in r.errors[0].message
    d.joinpath("empty.obj").write_text("# nothing\n")
    r = validate_bundle(_edit(bundle, lambda x: x["mesh"].__setitem__("path", "empty.obj")))
    assert _paths(r) == {"$.mesh.path"}
    assert "empty" in r.errors[0].message or "not a triangle mesh" in r.errors[0].message


def test_bad_bundle_writes_nothing(bundle, tmp_path):
    from skinrender.avatar.maps import avatar_maps

    (bundle.parent / "albedo.png").unlink()
    before = sorted(p.name for p in bundle.parent.iterdir())
    text = bundle.read_text()
    with pytest.raises(SkinrenderError, match=r"\$\.texture\.path"):
        avatar_maps(bundle)
    assert sorted(p.name for p in bundle.parent.iterdir()) == before and bundle.read_text() == text


def test_write_bundle_maps_writes_exr_references_them_and_refuses_to_overwrite(bundle):
    from skinrender.avatar.bundle import check_new_maps, map_file_name, write_bundle_maps
    from skinrender.io.exr import read_exr

    b = load_bundle(bundle)
    assert map_file_name(b, "perfusion") == "head.avatar.perfusion.exr"
    with pytest.raises(SkinrenderError, match="unknown map"):
        map_file_name(b, "albedo")
    targets = check_new_maps(b, ("melanin", "blood"))
    assert targets == {"melanin": b.folder / "head.avatar.melanin.exr", "blood": b.folder / "head.avatar.blood.exr"}
    mel = np.full((32, 32), 0.1, np.float32)      # half the 64 x 64 texture: 2^-1
    blood = np.linspace(0, 0.05, 32 * 32, dtype=np.float32).reshape(32, 32)
    files = write_bundle_maps(b, {"melanin": mel, "blood": blood},
                              {"melanin": {"quantity": "melanin"}, "blood": {"quantity": "blood"}},
                              "test_step", {"note": "written by the test"})
    assert files == targets
    chans, attrs = read_exr(files["blood"])
    np.testing.assert_array_equal(chans["Y"], blood)
    assert attrs["quantity"] == "blood"
    data = json.loads(bundle.read_text())
    assert data["maps"] == {"melanin": {"path": "head.avatar.melanin.exr", "channel": "Y"},
                            "blood": {"path": "head.avatar.blood.exr", "channel": "Y"}}
    assert data["provenance"]["test_step"] == {"note": "written by the test"}
    assert data["provenance"]["make_bundle"]               # earlier provenance is kept
    assert validate_bundle(bundle).ok
    np.testing.assert_array_equal(load_bundle(bundle).load_map("melanin"), mel)
    again = load_bundle(bundle)
    with pytest.raises(SkinrenderError, match=r"map 'melanin' already exists .*--overwrite"):
        check_new_maps(again, ("skin_mask", "melanin"))
    (b.folder / "head.avatar.skin_mask.exr").write_bytes(b"")      # a file alone also blocks
    with pytest.raises(SkinrenderError, match="map 'skin_mask' already exists"):
        check_new_maps(again, ("skin_mask",))
    assert set(check_new_maps(again, ("skin_mask", "melanin"), overwrite=True)) == {"skin_mask", "melanin"}


def test_a_failed_map_write_leaves_no_orphan_that_blocks_the_rerun(bundle, monkeypatch):
    from skinrender.avatar.bundle import check_new_maps, write_bundle_maps
    from skinrender.io import exr
    from skinrender.io.outputs import owned_by_skinrender

    b = load_bundle(bundle)
    text, before = bundle.read_text(), sorted(p.name for p in b.folder.iterdir())
    real, calls = exr.write_exr, []

    def disk_full_on_the_second(path, *a, **k):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(path))
        return real(path, *a, **k)

    monkeypatch.setattr(exr, "write_exr", disk_full_on_the_second)
    maps = {"melanin": np.full((32, 32), 0.1, np.float32), "blood": np.full((32, 32), 0.02, np.float32)}
    attrs = {"melanin": {}, "blood": {}}
    with pytest.raises(OSError, match="No space"):
        write_bundle_maps(b, maps, attrs, "test_step", {})
    assert sorted(p.name for p in b.folder.iterdir()) == before and bundle.read_text() == text
    monkeypatch.setattr(exr, "write_exr", real)
    assert set(check_new_maps(b, ("melanin", "blood"))) == {"melanin", "blood"}      # the rerun is not blocked
    files = write_bundle_maps(b, maps, attrs, "test_step", {})
    assert all(owned_by_skinrender(p) for p in files.values()) and owned_by_skinrender(bundle)
    # a map file skinrender wrote that the bundle does not name (a run that stopped in between) does not block
    (b.folder / "head.avatar.perfusion.exr").write_bytes(b"x")
    from skinrender.io.outputs import record_output

    record_output(b.folder / "head.avatar.perfusion.exr")
    assert "perfusion" in check_new_maps(load_bundle(bundle), ("perfusion",))


# ----------------------------------------------------------------------------- make-bundle

def test_make_bundle_refuses_overwrite_and_outside_files(bundle, tmp_path_factory):
    mesh = bundle.parent / "head.obj"
    with pytest.raises(SkinrenderError, match="already exists"):
        make_bundle(mesh)
    assert make_bundle(mesh, overwrite=True, length_unit="cm") == bundle
    assert json.loads(bundle.read_text())["mesh"]["length_unit"] == "cm"
    other = tmp_path_factory.mktemp("elsewhere") / "b.json"
    with pytest.raises(SkinrenderError, match="outside the bundle's folder"):
        make_bundle(mesh, out=other)


def test_make_bundle_refuses_a_folder_or_a_name_that_is_not_json(bundle):
    mesh = bundle.parent / "head.obj"
    (bundle.parent / "sub").mkdir()
    for out in (bundle.parent / "sub", f"{bundle.parent / 'new'}/"):
        with pytest.raises(SkinrenderError, match=r"is a folder; give the bundle's file name, e\.g\. .*head\.avatar\.json"):
            make_bundle(mesh, out=out, overwrite=True)
    with pytest.raises(SkinrenderError, match=r"a bundle is a JSON file; give a name ending in \.json"):
        make_bundle(mesh, out=bundle.parent / "head.txt")
    assert (bundle.parent / "sub").is_dir() and not (bundle.parent / "new").exists()


@pytest.mark.parametrize("content, words", [(b"\x00\xff garbage \x13\x37" * 10, "it is not UTF-8 text"),
                                             (b"v 1 2\nf 1 2 3 4 5\nnot obj at all {{{\n", "")])
def test_make_bundle_on_a_file_that_is_not_a_mesh(tmp_path, content, words):
    (tmp_path / "garbage.obj").write_bytes(content)
    _write_png(tmp_path / "albedo.png", _skin_texture())
    with pytest.raises(SkinrenderError) as e:
        make_bundle(tmp_path / "garbage.obj", texture=tmp_path / "albedo.png")
    msg = str(e.value)
    assert "garbage.obj" in msg and words in msg and "\n" not in msg and "charset_normalizer" not in msg, msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["albedo.png", "garbage.obj"]


def test_cli_prints_one_error_line_and_the_report_on_stdout(bundle, capsys):
    from skinrender.cli.main import main

    (bundle.parent / "albedo.png").unlink()
    _edit(bundle, lambda d: d["mesh"].__setitem__("length_unit", "km"))
    assert main(["validate-asset", str(bundle)]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith(f"skinrender: error: bundle '{bundle}' is not usable: $.mesh")
    assert "NOT usable (1 error(s)" in out and "'km' is not one of m, cm, mm, in" in out
    assert main(["validate-asset", str(bundle.parent / "loop.json")]) == 2
    assert capsys.readouterr().err.endswith("$: the file does not exist; check the path\n")


def test_guess_length_unit():
    assert guess_length_unit(321.0) == "mm"
    assert guess_length_unit(0.32) == "m"
    assert guess_length_unit(30.0) == "cm"


def test_cli_exit_status(bundle, capsys):
    from skinrender.cli.avatar import add_avatar_parsers

    ap = argparse.ArgumentParser()
    add_avatar_parsers(ap.add_subparsers())
    a = ap.parse_args(["validate-asset", str(bundle), "--json"])
    assert a.func(a) == 0 and json.loads(capsys.readouterr().out)["ok"] is True
    (bundle.parent / "albedo.png").unlink()
    a = ap.parse_args(["validate-asset", str(bundle)])
    assert a.func(a) == 2 and "$.texture.path" in capsys.readouterr().err


# ----------------------------------------------------------------------------- mesh

def test_up_axis_rotations_are_proper_and_map_up_to_y():
    for ax in ("+X", "-X", "+Y", "-Y", "+Z", "-Z"):
        R = up_axis_rotation(ax)
        e = np.zeros(3)
        e["XYZ".index(ax[1])] = 1.0 if ax[0] == "+" else -1.0
        np.testing.assert_allclose(R @ e, [0, 1, 0])
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)


def test_sphere_units_normals_and_seams(bundle):
    d = load_mesh(bundle.parent / "head.obj", length_unit="mm", up_axis="+Z")
    r = np.linalg.norm(d.positions_m, axis=1)
    np.testing.assert_allclose(r, 0.12, rtol=1e-5)             # 120 mm -> 0.12 m
    np.testing.assert_allclose(np.linalg.norm(d.normals, axis=1), 1.0, atol=1e-9)
    assert np.all(np.einsum("ij,ij->i", d.normals, d.positions_m / r[:, None]) > 0.95)   # outward
    assert d.n_vertices > d.n_positions == 162                  # seam split kept; icosphere(2): 162 positions
    # welded normals: split copies of a position share one normal
    for i in np.nonzero(np.bincount(d.weld_index) > 1)[0][:5]:
        copies = np.nonzero(d.weld_index == i)[0]
        np.testing.assert_allclose(d.normals[copies], d.normals[copies[0]][None].repeat(len(copies), 0))


def test_uv_to_pixel_and_rasterise_full_quad():
    import trimesh

    tm = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], faces=[[0, 1, 2], [0, 2, 3]],
                         process=False)
    tm.visual = trimesh.visual.TextureVisuals(uv=[[0, 0], [1, 0], [1, 1], [0, 1]])
    d = mesh_data_from_trimesh(tm)
    fi, bary = rasterise_uv(d, 8, 4)
    assert np.all(fi >= 0)
    np.testing.assert_allclose(bary.sum(-1), 1.0, atol=1e-6)
    # v = 1 is the top row: the texel (row 0, col 0) centre lies in face 1 (0-2-3 holds the top-left corner)
    assert fi[0, 0] == 1 and fi[-1, -1] == 0
    np.testing.assert_allclose(uv_to_pixel(np.array([[0.0, 1.0]]), 8, 4), [[-0.5, -0.5]])


def test_non_manifold_edge_count_ignores_seams_and_boundaries():
    faces = np.array([[0, 1, 2], [3, 4, 5]])      # the same triangle twice, with split vertices
    weld = np.array([0, 1, 2, 0, 1, 2])
    assert non_manifold_edge_count(faces, weld) == 0
    faces3 = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    assert non_manifold_edge_count(faces3, np.arange(5)) == 1


def test_james_seams_are_kept_and_units_are_metres(james_dir):
    d = load_mesh(james_dir / "james.obj", length_unit="mm", up_axis="+Y")
    # the scan's own README (menpo3d james): 6393 positions, 12228 triangles
    assert d.n_positions == 6393 and d.n_faces == 12228
    assert d.n_vertices >= d.n_positions and d.n_vertices == 6680   # split at UV seams (6680 'vt' records)
    ext = d.positions_m.max(0) - d.positions_m.min(0)
    assert 0.15 < ext.max() < 0.5                                    # a head in metres
    assert texture_from_mtl(james_dir / "james.obj").name == "james.jpg"


@pytest.mark.render
def test_mitsuba_mesh_matches_counts_and_mitsubas_own_obj_loader(tmp_path):
    """Our mi.Mesh equals Mitsuba's OBJ loader on the same file: counts, positions, flipped UVs."""
    from skinrender.avatar.mesh import to_mitsuba_mesh
    from skinrender.render.backend import mitsuba

    obj = _sphere_obj(tmp_path, radius_mm=1.0)
    d = load_mesh(obj, length_unit="m", up_axis="+Y")
    mi = mitsuba("llvm_ad_spectral")
    ours = to_mitsuba_mesh(d, name="s")
    theirs = mi.load_dict({"type": "obj", "filename": str(obj)})
    assert ours.vertex_count() == theirs.vertex_count() == d.n_vertices
    assert ours.face_count() == theirs.face_count() == d.n_faces
    po, pt = mi.traverse(ours), mi.traverse(theirs)
    a = np.c_[np.array(po["vertex_positions"]).reshape(-1, 3), np.array(po["vertex_texcoords"]).reshape(-1, 2)]
    b = np.c_[np.array(pt["vertex_positions"]).reshape(-1, 3), np.array(pt["vertex_texcoords"]).reshape(-1, 2)]
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(b).query(a)
    assert dist.max() < 1e-5
    # the mesh renders: a ray down the -z axis hits the sphere at z = +1
    scene = mi.load_dict({"type": "scene", "s": ours})
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(0, 0, 5), mi.Vector3f(0, 0, -1)))
    assert bool(si.is_valid()[0]) and abs(float(si.t[0]) - 4.0) < 0.01

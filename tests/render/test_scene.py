"""skinrender.render.scene: a scene Mitsuba refuses is one line that names the scene and says what to do."""

from pathlib import Path

import pytest

from skinrender.errors import SkinrenderError
from skinrender.render.scene import check_referenced_files, mitsuba_error_line

pytestmark = pytest.mark.render

#: The message Mitsuba 3.6 gives for a Python plugin (the skin BSDF) that raised: a traceback inside it.
PLUGIN_TRACEBACK = (
    '[parser.cpp:1718] At s.xml (line 3, col 25): failed to instantiate bsdf plugin of type "skin": Traceback (most '
    'recent call last):\n  File "<string>", line 7, in <module>\n  File "/x/skin_plugin.py", line 168, in __init__\n'
    "skinrender.errors.SkinrenderError: skin BSDF 'roughness' must be a finite number in [0.0001, 1] (got 7.0)\n")

HEADER = ('<scene version="3.0.0"><default name="spp" value="2"/><default name="res_w" value="8"/>'
          '<default name="res_h" value="6"/><sensor type="perspective"><sampler type="independent">'
          '<integer name="sample_count" value="$spp"/></sampler><film type="hdrfilm">'
          '<integer name="width" value="$res_w"/><integer name="height" value="$res_h"/></film></sensor>\n')


def test_a_traceback_inside_mitsubas_message_becomes_its_last_line():
    line = mitsuba_error_line(PLUGIN_TRACEBACK)
    assert line == ('At s.xml (line 3, col 25): failed to instantiate bsdf plugin of type "skin": skin BSDF '
                    "'roughness' must be a finite number in [0.0001, 1] (got 7.0)")
    two = mitsuba_error_line('[parser.cpp:444] While loading s.xml (line 2, col 9): Found 1 unreferenced property '
                             'in bsdf plugin of type "diffuse":\n  - float "nonsense": 1')
    assert two == ('While loading s.xml (line 2, col 9): Found 1 unreferenced property in bsdf plugin of type '
                   '"diffuse": - float "nonsense": 1')
    assert mitsuba_error_line("") == "no message" and len(mitsuba_error_line("x" * 5000)) == 400


def test_missing_files_are_one_line_with_the_parameter_to_set(tmp_path):
    scene = tmp_path / "s.xml"
    scene.write_text(HEADER + '<default name="mesh" value="gone.ply"/>\n'
                     '<shape type="ply"><string name="filename" value="$mesh"/></shape>\n'
                     '<shape type="ply"><string name="filename" value="lost.ply"/></shape></scene>')
    with pytest.raises(SkinrenderError) as e:
        check_referenced_files(scene)
    msg = str(e.value)
    assert "\n" not in msg and "gone.ply" in msg and "mesh=..." in msg and "lost.ply" in msg
    assert msg.endswith("create them or fix the paths in the scene")


@pytest.fixture(scope="module")
def load_scene(tmp_path_factory):
    """``load_scene`` with the skin BSDF on a coarse table (conftest restores the default table afterwards)."""
    from skinrender.optics.lut import build_lut
    from skinrender.render import backend, skin_bsdf

    if backend.find_libllvm() is None:  # pragma: no cover - machine dependent
        pytest.skip(f"Mitsuba's LLVM backend needs libLLVM: {backend.INSTALL_HINT}")
    from skinrender.render.scene import load_scene

    skin_bsdf.set_default_lut(build_lut(tmp_path_factory.mktemp("lut") / "fast.npz", fast=True, progress=False))
    return load_scene


@pytest.mark.parametrize("body, params, expect", [
    ('<integrator type="nope"/>', {}, 'Plugin "nope" not found'),
    ('<default name="x" value="1"/>\n<shape type="sphere"><bsdf type="diffuse"><float name="nonsense" value="$x"/>'
     "</bsdf></shape>", {"x": 2}, 'unreferenced property in bsdf plugin of type "diffuse": - float "nonsense"'),
    ('<default name="fov" value="40"/>\n<sensor type="perspective"><float name="fov" value="$fov"/></sensor>',
     {"fov": "abc"}, "could not parse floating point value"),
    ('<shape type="sphere"><bsdf type="skin"><string name="melanin" value="x"/></bsdf></shape>', {},
     'The property "melanin" has the wrong type'),
    ('<default name="r" value="0.3"/>\n<shape type="sphere"><bsdf type="skin"><float name="roughness" value="$r"/>'
     "</bsdf></shape>", {"r": 7}, "skin BSDF 'roughness' must be"),
])
def test_a_scene_mitsuba_refuses_is_one_line_naming_the_scene(load_scene, tmp_path, body, params, expect):
    scene = tmp_path / "bad.xml"
    scene.write_text(HEADER + body + "\n</scene>\n")
    with pytest.raises(SkinrenderError) as e:
        load_scene(scene, variant="llvm_ad_spectral", **params)
    msg = str(e.value)
    assert "\n" not in msg and "Traceback" not in msg and "parser.cpp" not in msg, msg
    assert msg.startswith(f"Mitsuba could not load scene '{scene}': ") and expect in msg, msg
    if params:       # the advice names the line of the scene and the value the caller gave there
        name, value = next(iter(params.items()))
        assert f"line 3 of '{scene}' uses {name}={value!r}" in msg, msg
    else:
        assert f"of the scene file '{scene}'" in msg, msg
    assert Path(scene).read_text().startswith("<scene")

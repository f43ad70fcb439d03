"""The README's promises, kept under attack: every command, run as a user would (a subprocess), on tiny bad inputs.

Each attack asserts:
- exit status 2 (130 for an interrupt);
- exactly one line on stderr, no traceback;
- no file or folder appears or changes apart from what existed before (``--overwrite`` attacks: the user's own files
  are untouched).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import make_sphere_bundle

pytestmark = pytest.mark.slow


# --------------------------------------------------------------------------- harness

def _tree(root: Path) -> dict[str, tuple]:
    """Every path under ``root`` with its kind, size and modification time."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            out[str(p.relative_to(root))] = (p.is_dir(), st.st_size, st.st_mtime_ns)
    return out


def _env(tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "SKINRENDER_DEBUG"}
    env["SKINRENDER_CACHE"] = os.environ["SKINRENDER_CACHE"]      # the session's hermetic cache (conftest)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2])
    return env


def run_cli(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "skinrender.cli.main", *args], cwd=cwd, env=_env(cwd),
                          capture_output=True, text=True, timeout=timeout)


def attack(args: list[str], cwd: Path, *, status: int = 2, match: str | None = None, changes: bool = False):
    """Run one attack in ``cwd``; check status, one stderr line, and that nothing in ``cwd`` changed."""
    before = _tree(cwd)
    r = run_cli(args, cwd)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == status, (args, r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr, (args, r.stderr[-2000:])
    assert len(lines) == 1, (args, lines)
    if match is not None:
        assert match.lower() in lines[0].lower(), (args, lines[0])
    if not changes:
        assert _tree(cwd) == before, (args, sorted(set(_tree(cwd)) ^ set(before)))
    return lines[0]


@pytest.fixture
def work(tmp_path):
    """A working folder with a small photo without a face, a CSV and a user's own files."""
    import imageio.v3 as iio

    yy, xx = np.mgrid[:32, :40]
    iio.imwrite(tmp_path / "photo.png", np.stack([100 + xx, 120 + yy, 90 + (xx + yy) // 2], -1).astype(np.uint8))
    (tmp_path / "mydir").mkdir()
    (tmp_path / "mydir" / "notes.txt").write_text("my own notes")
    (tmp_path / "mydir" / "photo.png").write_bytes((tmp_path / "photo.png").read_bytes())
    (tmp_path / "a_file").write_text("not a folder")
    return tmp_path


def _csv(path: Path, bpm: float, seconds: float = 10.0, rate_hz: float = 50.0, gap_at_s: float | None = None):
    t = np.arange(0, seconds, 1 / rate_hz)
    if gap_at_s is not None:
        t = np.concatenate([t[t < gap_at_s], t[t >= gap_at_s] + 30.0])
    v = np.sin(2 * np.pi * bpm / 60 * t)
    path.write_text("t_s,value\n" + "\n".join(f"{a:.4f},{b:.5f}" for a, b in zip(t, v)) + "\n")
    return path


FAST = ["--duration", "5", "--fps", "10", "--mask", "uniform"]


# --------------------------------------------------------------------------- data loss

@pytest.mark.parametrize("args", [
    ["animate", "photo.png", "-o", "mydir", "--overwrite"] + FAST,
    ["stimuli", "photo.png", "-o", "mydir", "--overwrite", "--duration", "5"],
    ["weights", "--table", "-o", "mydir", "--overwrite"],
    ["demo", "-o", "mydir", "--overwrite", "--no-render", "--no-observer"],
])
def test_overwrite_never_replaces_a_folder_skinrender_did_not_write(work, args):
    attack(args, work, match="not written by skinrender")
    assert (work / "mydir" / "notes.txt").read_text() == "my own notes"


def test_overwrite_replaces_what_skinrender_wrote(work):
    r = run_cli(["animate", "photo.png", "-o", "clip"] + FAST, work)
    assert r.returncode == 0, r.stderr
    (work / "clip" / "mine.txt").write_text("added by the user")          # no longer only skinrender's
    attack(["animate", "photo.png", "-o", "clip", "--overwrite"] + FAST, work, match="not written by skinrender")
    (work / "clip" / "mine.txt").unlink()
    r = run_cli(["animate", "photo.png", "-o", "clip", "--overwrite", "--bpm", "90"] + FAST, work)
    assert r.returncode == 0, r.stderr
    assert json.loads((work / "clip" / "groundtruth.json").read_text())["heart_rate_bpm"] == 90


@pytest.mark.parametrize("args, match", [
    (["animate", "photo.png", "-o", "photo.png", "--overwrite"] + FAST, "input"),
    (["animate", "mydir/photo.png", "-o", "mydir", "--overwrite"] + FAST, "input"),
    (["animate", "photo.png", "-o", "a_file/clip.mkv"] + FAST, "a_file"),
    (["animate", "photo.png", "-o", "missing/clip.mkv"] + FAST, "does not exist"),
    (["animate", "photo.png", "-o", ".", "--overwrite"] + FAST, None),
    (["animate", "photo.png", "-o", "..", "--overwrite"] + FAST, None),
    (["build-lut", "--fast", "-o", "a_file"], ".npz"),
    (["build-lut", "--fast", "-o", "missing/sub/lut.npz"], "does not exist"),
    (["perfusion", "photo.png", "-o", "m.png", "--method", "uniform", "--figure", "a_file/fig.png"], "a_file"),
])
def test_bad_output_paths(work, args, match):
    attack(args, work, match=match)


def test_build_lut_refuses_an_existing_file(work):
    (work / "lut.npz").write_bytes(b"precious")
    attack(["build-lut", "--fast", "-o", "lut.npz"], work, match="already exists")
    assert (work / "lut.npz").read_bytes() == b"precious"


def test_a_second_run_into_a_locked_folder_fails_at_once(work):
    from skinrender.io.outputs import output_lock

    with output_lock(work / "clip"):
        attack(["animate", "photo.png", "-o", "clip"] + FAST, work, match="in use", changes=True)


# --------------------------------------------------------------------------- false ground truth

@pytest.mark.parametrize("extra, match", [
    (["--fps", "4", "--bpm", "180"], "nyquist"),
    (["--gamma", "1e30"], "--gamma"),
    (["--green-pp-percent", "1e9"], "--green-pp-percent"),
    (["--bpm", "nan"], "--bpm"),
    (["--duration", "1e9"], "--duration"),
])
def test_animate_refuses_what_would_make_the_sidecar_lie(work, extra, match):
    attack(["animate", "photo.png", "-o", "clip.mkv", "--mask", "uniform", "--duration", "5", "--fps", "10"] + extra,
           work, match=match)


def test_recorded_waveform_outside_the_heart_rate_range(work):
    _csv(work / "fast.csv", bpm=300)
    attack(["animate", "photo.png", "-o", "clip.mkv", "--waveform", "fast.csv"] + FAST, work, match="BPM")


def test_recorded_waveform_with_a_long_gap(work):
    _csv(work / "gap.csv", bpm=70, seconds=20, gap_at_s=5.0)
    attack(["animate", "photo.png", "-o", "clip.mkv", "--waveform", "gap.csv"] + FAST, work, match="gap")


def test_all_zero_mask(work):
    np.save(work / "zero.npy", np.zeros((32, 40)))
    attack(["animate", "photo.png", "-o", "clip.mkv", "--mask", "zero.npy", "--duration", "5", "--fps", "10"], work,
           match="mask")


def test_truncated_video_input(work):
    r = run_cli(["animate", "photo.png", "-o", "clip.mkv", "--mask", "uniform", "--duration", "5", "--fps", "30"],
                work)
    assert r.returncode == 0, r.stderr
    data = (work / "clip.mkv").read_bytes()
    (work / "cut.mkv").write_bytes(data[: len(data) // 2])
    attack(["animate", "cut.mkv", "-o", "out.mkv", "--mask", "uniform"], work, match="frames")


def test_video_without_a_face_and_bad_track_option(work):
    """A video in which no frame has a face: one line naming what to do, nothing written; a bad --track value."""
    r = run_cli(["animate", "photo.png", "-o", "noface.mkv", "--mask", "uniform", "--duration", "1", "--fps", "30"],
                work)
    assert r.returncode == 0, r.stderr
    line = attack(["animate", "noface.mkv", "-o", "out.mkv"], work, match="no face found in any of the 30 frames")
    assert "--track off" in line and "--mask uniform" in line
    attack(["animate", "noface.mkv", "-o", "out.mkv", "--track", "sideways"], work, match="--track")


@pytest.mark.parametrize("args, match", [
    (["--panel", "--true-bpm", "nan"], "--true-bpm"),
    (["--panel", "--true-bpm", "-5"], "--true-bpm"),
    (["--true-bpm", "72"], "--panel"),
    (["--panel", "--model", "PhysNet.rlap"], "--panel"),
])
def test_observe_panel_refuses_bad_options(work, args, match):
    attack(["observe", "missing.mkv"] + args, work, match=match)


@pytest.mark.parametrize("args, match", [
    (["--amplitude", "1e9"], "--amplitude"),
    (["--param", "melanin_1=nan"], "melanin_1"),
    (["--spp", "0"], "--spp"),
    (["--resolution", "99999x99999"], "memory"),
    (["--fps", "4", "--bpm", "180"], "nyquist"),
])
def test_render_refuses_bad_parameters(work, args, match):
    from skinrender.render.scene import CHART_SCENE, scenes_dir

    attack(["render", str(scenes_dir() / CHART_SCENE), "-o", "seq", "--frames", "2", "--spp", "2",
            "--resolution", "16x12"] + args, work, match=match)


def test_weights_rendered_with_zero_spp(work):
    attack(["weights", "--rendered", "--spp", "0"], work, match="--spp")


# --------------------------------------------------------------------------- messages

@pytest.mark.parametrize("args, match", [
    (["stimuli", "photo.png", "-o", "st", "--bpm", "abc"], "--bpm"),
    (["stimuli", "photo.png", "-o", "st", "--bpm", "60,60"], "--bpm"),
    (["animate", "missing.png", "-o", "x.mkv"], "missing.png"),
    (["animate", "text.png", "-o", "x.mkv"] + FAST, "text.png"),
    (["animate", "photo.png", "-o", "x.mkv", "--bogus"], "--bogus"),
    (["observe", "missing.mkv"], "missing.mkv"),
    (["make-bundle", "garbage.obj"], "garbage.obj"),
    (["validate-asset", "missing.json"], "missing.json"),
])
def test_one_line_messages(work, args, match):
    (work / "text.png").write_text("this is not a picture")
    (work / "garbage.obj").write_bytes(b"\x00\xff garbage \x13\x37" * 10)
    attack(args, work, match=match)


@pytest.mark.parametrize("cmd", ["stimuli", "perfusion"])
def test_no_face_suggests_only_options_the_command_has(work, cmd):
    args = ["stimuli", "photo.png", "-o", "st", "--duration", "5"] if cmd == "stimuli" else \
        ["perfusion", "photo.png", "-o", "m.png"]
    line = attack(args, work, match="face")
    assert "--mask" not in line or cmd == "animate"


def test_observe_frame_folders(work):
    import imageio.v3 as iio

    bad = {"malformed": "{not json", "empty": "", "fps0": json.dumps({"fps": 0})}
    for name, text in bad.items():
        d = work / name
        d.mkdir()
        for i in range(3):
            iio.imwrite(d / f"frame_{i:05d}.png", np.zeros((8, 8, 3), np.uint8))
        (d / "groundtruth.json").write_text(text)
        attack(["observe", name], work)
    d = work / "mixed"
    d.mkdir()
    iio.imwrite(d / "frame_00000.png", np.zeros((8, 8, 3), np.uint8))
    iio.imwrite(d / "frame_00001.png", np.zeros((9, 8, 3), np.uint8))
    attack(["observe", "mixed"], work)
    d = work / "zero"
    d.mkdir()
    (d / "frame_00000.png").write_bytes(b"")
    attack(["observe", "zero"], work)


def test_validate_asset_edge_cases(work):
    loop = work / "loop.json"
    os.symlink(loop, loop)
    attack(["validate-asset", "loop.json"], work)
    attack(["validate-asset", "x" * 300 + ".json"], work)
    # a NUL byte cannot reach a program through argv (subprocess refuses it): it comes in a bundle's path
    b = make_sphere_bundle(work / "scan")
    data = json.loads(b.read_text())
    data["mesh"]["path"] = "a\x00b.obj"
    b.write_text(json.dumps(data))
    attack(["validate-asset", str(b.relative_to(work))], work, match="NUL")
    (work / "deep.json").write_text("[" * 100000 + "]" * 100000)
    attack(["validate-asset", "deep.json"], work)
    (work / "big.json").write_text('{"format": ' + "9" * 5000 + "}")
    attack(["validate-asset", "big.json"], work)


def test_escaping_bundle_path_is_worded_for_people(work):
    b = make_sphere_bundle(work / "scan")
    data = json.loads(b.read_text())
    data["mesh"]["path"] = "../outside.obj"
    b.write_text(json.dumps(data))
    line = attack(["validate-asset", str(b.relative_to(work))], work, status=2)
    assert "anyOf" not in line and "should not be valid" not in line


# --------------------------------------------------------------------------- the broken README example

def test_render_avatar_with_a_relative_output_folder(work):
    b = make_sphere_bundle(work / "scan")
    r = run_cli(["render-avatar", str(b.relative_to(work)), "-o", "seq/", "--frames", "2", "--spp", "2",
                 "--resolution", "16x16", "--no-preview", "--no-progress"], work, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert len(list((work / "seq").glob("frame_*.exr"))) == 2
    from skinrender.render.scene import scenes_dir

    leftovers = [p for p in [*work.rglob("avatar_mesh_*.ply"), *scenes_dir().rglob("avatar_mesh_*.ply")]
                 if p.parent != work / "seq"]
    assert not leftovers, leftovers


def test_render_avatar_bad_rate_leaves_nothing(work):
    b = make_sphere_bundle(work / "scan")
    attack(["render-avatar", str(b.relative_to(work)), "-o", "seq", "--bpm", "500", "--frames", "2"], work,
           match="--bpm")


@pytest.mark.parametrize("args, match", [
    (["--motion", "spin"], "neither a preset"),
    (["--motion", "bad.csv"], "unknown column"),
    (["--motion", "turn", "--fast"], "fast path"),
    (["--exr-compression", "dwaa"], "invalid choice"),
])
def test_render_avatar_bad_motion_or_compression_leaves_nothing(work, args, match):
    b = make_sphere_bundle(work / "scan")
    (work / "bad.csv").write_text("yaw_deg,spin\n1,2\n1,2\n")
    attack(["render-avatar", str(b.relative_to(work)), "-o", "seq", "--frames", "2", *args], work, match=match)


# --------------------------------------------------------------------------- Ctrl-C

def _interrupt(args: list[str], cwd: Path, after_s: float, until=None) -> subprocess.CompletedProcess:
    """Run a command and send it SIGINT after ``after_s`` seconds, or as soon as ``until()`` is true (at most
    ``after_s`` seconds)."""
    p = subprocess.Popen([sys.executable, "-m", "skinrender.cli.main", *args], cwd=cwd, env=_env(cwd),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < after_s and p.poll() is None and not (until is not None and until()):
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    return subprocess.CompletedProcess(args, p.returncode, out, err)


@pytest.mark.parametrize("after_s", [1.5, 4.0])
def test_ctrl_c_during_animate_exits_130_and_leaves_nothing(work, after_s):
    import imageio.v3 as iio

    yy, xx = np.mgrid[:480, :640]         # large enough that 60 s of clip take longer than the interrupt's delay
    iio.imwrite(work / "big.png", np.stack([60 + xx // 4, 80 + yy // 4, 90 + (xx + yy) // 8], -1).astype(np.uint8))
    before = _tree(work)
    r = _interrupt(["animate", "big.png", "-o", "clip.mkv", "--duration", "60", "--fps", "30", "--mask", "uniform",
                    "--quiet"], work, after_s)                  # --quiet: no progress bar between the stderr lines
    if r.returncode == 0:
        pytest.skip("the clip was finished before the interrupt arrived")
    assert r.returncode == 130, r.stderr[-2000:]
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, lines
    assert _tree(work) == before


def test_stale_partial_files_of_a_killed_run_are_removed(work):
    # temporary names carry the writer's pid (skinrender.io.atomic.temporary_name); 999999999 exceeds any pid_max
    (work / ".clip.part-999999999-deadbeef.mkv").write_bytes(b"half a clip")
    (work / ".clip.part-999999999-0badcafe.json").write_text("{")
    (work / f".clip.part-{os.getpid()}-feedface.mkv").write_bytes(b"a live writer's")   # its process runs: kept
    r = run_cli(["animate", "photo.png", "-o", "clip.mkv"] + FAST, work)
    assert r.returncode == 0, r.stderr
    assert not (work / ".clip.part-999999999-deadbeef.mkv").exists()
    assert not (work / ".clip.part-999999999-0badcafe.json").exists()
    assert (work / f".clip.part-{os.getpid()}-feedface.mkv").exists()


def _render_args(out: str, frames: int = 2, *extra: str) -> list[str]:
    from skinrender.render.scene import CHART_SCENE, scenes_dir

    return ["render", str(scenes_dir() / CHART_SCENE), "-o", out, "--frames", str(frames), "--spp", "1",
            "--resolution", "16x12", "--exact", "--no-progress", *extra]


def test_a_sequence_folder_is_replaced_only_when_it_is_skinrenders(work):
    from skinrender.io.outputs import MANIFEST, manifest_files, output_lock

    r = run_cli(_render_args("seq"), work, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert sorted(manifest_files(work / "seq")) == ["frame_00000.exr", "frame_00001.exr", "sequence.json"]
    assert (work / "seq" / MANIFEST).is_file()
    (work / "seq" / "notes.txt").write_text("the user's")
    attack(_render_args("seq", 2, "--overwrite"), work, match="not written by skinrender")
    attack(_render_args("mydir"), work, match="not a skinrender sequence")
    attack(_render_args("a_file"), work, match="is a file")
    with output_lock(work / "seq"):
        attack(_render_args("seq", 3), work, match="in use", changes=True)
    assert (work / "seq" / "notes.txt").read_text() == "the user's"
    (work / "seq" / "notes.txt").unlink()
    r = run_cli(_render_args("seq", 3, "--overwrite"), work, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads((work / "seq" / "sequence.json").read_text())["n_frames"] == 3


def test_ctrl_c_during_an_exact_render_keeps_the_frames_for_resuming(work):
    frames = lambda: len(list((work / "seq").glob("frame_*.exr")))
    r = _interrupt(_render_args("seq", 400), work, 600, until=lambda: frames() >= 2)
    if r.returncode == 0:
        pytest.skip("the sequence was finished before the interrupt arrived")
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 130 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    side = json.loads((work / "seq" / "sequence.json").read_text())
    kept = sum(f["complete"] for f in side["frames"])
    assert kept >= 2 and f"{kept} of 400 frames kept in seq; rerun the same command to resume" in lines[0]
    assert not [p.name for p in (work / "seq").iterdir() if ".part-" in p.name]


def test_ctrl_c_while_render_avatar_loads_its_scene(work):
    b = make_sphere_bundle(work / "scan")
    before = _tree(work)
    r = _interrupt(["render-avatar", str(b.relative_to(work)), "-o", "av", "--frames", "50", "--spp", "2",
                    "--resolution", "16x16", "--no-preview", "--no-progress", "--exact"], work, 600,
                   until=lambda: bool(list(work.glob("av/avatar_mesh_*.ply"))))
    if r.returncode == 0:
        pytest.skip("the sequence was finished before the interrupt arrived")
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 130 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "scene" not in lines[0]
    if "frames kept in av" not in lines[0]:            # interrupted before the first frame: nothing is left
        assert _tree(work) == before, sorted(set(_tree(work)) ^ set(before))


# --------------------------------------------------------------------------- fit-spectrum

def _spectrum_file(path: Path, *, start: int = 400, stop: int = 700, scale: float = 1.0, bad_cell: bool = False):
    """A small spectrum CSV (flat-ish made-up values, no fit needed: every attack fails before the fit)."""
    rows = [f"{w},{scale * (0.2 + w / 2000):.4f}" for w in range(start, stop + 1, 20)]
    if bad_cell:
        rows[2] = rows[2].split(",")[0] + ",0.3o"
    path.write_text("# made up\nwavelength_nm,arm\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("make, args, match", [
    (None, ["fit-spectrum", "missing.csv"], "missing.csv"),
    (dict(bad_cell=True), ["fit-spectrum", "s.csv"], "line 5, column 'arm': '0.3o' is not a number"),
    (dict(scale=100.0), ["fit-spectrum", "s.csv"], "--percent"),
    (dict(start=460), ["fit-spectrum", "s.csv"], "400-700 nm"),
    (dict(), ["fit-spectrum", "s.csv", "--json", "mine.json"], "already exists"),
    (dict(), ["fit-spectrum", "s.csv", "--json", "mine.json", "--overwrite"], "not written by skinrender"),
    (dict(), ["fit-spectrum", "s.csv", "--json", "a_file/fit.json"], "a_file"),
    (dict(), ["fit-spectrum", "s.csv", "--json", "s.json.txt"], ".json"),
    (dict(), ["fit-spectrum", "s.csv", "--geometry", "d8"], "--geometry"),
])
def test_fit_spectrum_refuses_bad_input(work, make, args, match):
    if make is not None:
        _spectrum_file(work / "s.csv", **make)
    (work / "mine.json").write_text('{"my": "own results"}')
    attack(args, work, match=match)
    assert (work / "mine.json").read_text() == '{"my": "own results"}'

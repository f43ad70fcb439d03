"""Variant choice and libLLVM discovery (skinrender/render/backend.py): one place, clear errors."""

import pytest

from skinrender.errors import SkinrenderError
from skinrender.render import backend


@pytest.fixture
def fake_libdir(tmp_path, monkeypatch):
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(backend, "_LIB_DIRS", (str(tmp_path),))
    return tmp_path


def test_newest_new_enough_libllvm_wins(fake_libdir):
    for name in ("libLLVM-14.so", "libLLVM-15.so.1", "libLLVM-17.so", "libLLVM.so.19.1"):
        (fake_libdir / name).write_bytes(b"")
    assert backend.find_libllvm().endswith("libLLVM.so.19.1")


def test_only_old_libllvm_gives_a_clear_error(fake_libdir):
    # Debian 12's default libLLVM 15 crashes Dr.Jit 1.5.0 (skinrender.render.backend.MIN_LLVM_MAJOR): never pick it
    (fake_libdir / "libLLVM-15.so").write_bytes(b"")
    assert backend.find_libllvm() is None
    with pytest.raises(SkinrenderError, match="libllvm19"):
        backend.choose_variant("llvm_ad_spectral")
    assert backend.choose_variant(None) in ("scalar_spectral", "cuda_ad_spectral")


def test_user_path_is_honoured(fake_libdir, monkeypatch):
    lib = fake_libdir / "custom-llvm.so"
    lib.write_bytes(b"")
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(lib))
    assert backend.find_libllvm() == str(lib)


def test_unknown_variant():
    with pytest.raises(SkinrenderError, match="unknown variant"):
        backend.choose_variant("llvm_ad_rgb_typo")


def test_render_command_reports_bad_variant(tmp_path, capsys):
    from skinrender.cli.main import main

    from pathlib import Path

    chart = Path(__file__).resolve().parents[2] / "scenes" / "skin_chart.xml"
    rc = main(["render", str(chart), "-o", str(tmp_path / "out"), "--variant", "nope"])
    assert rc == 2 and "unknown variant" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()

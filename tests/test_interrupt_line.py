"""The Ctrl-C line (and any error line) starts on a fresh line when a progress bar is on the screen (issue 21: the
line was glued to the tqdm bar), and the bar does not draw itself again under it."""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import pytest
from tqdm import tqdm

from skinrender import interrupts
from skinrender.cli import main as cli_main
from skinrender.errors import Interrupted

REPO = Path(__file__).resolve().parents[1]


def _command_with_a_bar(exc: BaseException):
    def func(args):
        bar = tqdm(total=10, desc="render", unit="frame", mininterval=0)
        bar.update(3)
        raise exc
    return types.SimpleNamespace(func=func)


@pytest.mark.parametrize("exc, line", [
    (KeyboardInterrupt(), "skinrender: interrupted; nothing half-written was kept"),
    (Interrupted("3 of 10 frames kept in seq; rerun the same command to resume"),
     "skinrender: interrupted; 3 of 10 frames kept in seq"),
])
def test_the_interrupt_line_starts_on_a_fresh_line_after_a_bar(capsys, exc, line):
    assert cli_main._run(_command_with_a_bar(exc)) == 130
    gc.collect()                                                 # the bar is freed and closed: it must not redraw
    err = capsys.readouterr().err
    assert "render:  30%" in err                                 # the bar was drawn
    head, _, tail = err.partition(line)
    assert head.endswith("\n") and tail.strip("\n") == tail.strip() == tail.split("\n")[0], repr(err[-300:])
    assert err.rstrip("\n").split("\n")[-1].startswith(line)


def test_an_error_after_a_bar_starts_on_a_fresh_line(capsys):
    from skinrender.errors import SkinrenderError

    with pytest.raises(SkinrenderError):
        cli_main._run(_command_with_a_bar(SkinrenderError("bad input")))
    assert capsys.readouterr().err.endswith("\n")


def test_without_a_live_bar_nothing_is_written(capsys):
    with tqdm(total=2, mininterval=0) as bar:
        bar.update(2)
    capsys.readouterr()
    interrupts.end_progress_bars()
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_ctrl_c_during_animate_with_its_bar(tmp_path):
    """The real command: interrupted while its bar runs, the interrupt's line stands alone and is the last."""
    import imageio.v3 as iio
    import numpy as np

    yy, xx = np.mgrid[:240, :320]
    iio.imwrite(tmp_path / "big.png", np.stack([60 + xx // 2, 80 + yy // 2, 90 + (xx + yy) // 4], -1).astype(np.uint8))
    env = {k: v for k, v in os.environ.items() if k != "SKINRENDER_DEBUG"}
    env["PYTHONPATH"] = str(REPO)
    p = subprocess.Popen([sys.executable, "-m", "skinrender.cli.main", "animate", "big.png", "-o", "clip.mkv",
                          "--duration", "120", "--fps", "30", "--mask", "uniform", "--gamma", "0.15"], cwd=tmp_path,
                         env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE)
    err = bytearray()

    def read():
        while byte := p.stderr.read(1):
            err.extend(byte)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t0 = time.monotonic()
    while b"frame/s]" not in err and p.poll() is None and time.monotonic() - t0 < 240:
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    p.wait(timeout=120)
    reader.join(timeout=10)
    text = err.decode()
    if p.returncode == 0:
        pytest.skip("the clip was finished before the interrupt arrived")
    assert p.returncode == 130 and "frame/s]" in text, text[-1000:]
    assert text.endswith("\n") and "Traceback" not in text
    last = text.rstrip("\n").split("\n")[-1]
    assert last == "skinrender: interrupted; nothing half-written was kept", repr(text[-400:])
    assert sorted(x.name for x in tmp_path.iterdir()) == ["big.png"]

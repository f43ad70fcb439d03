"""The ``skinrender render`` command.

``skinrender render SCENE.xml -o DIR [--frames N] [--fps F] [--bpm B] [--spp N]
[--resolution WxH] [--amplitude A] [--seed N] [--fast|--exact] [--variant V]
[--waveform data|sine] [--overwrite]`` renders a pulse sequence into ``DIR``
(see :mod:`skinrender.render.sequence`); re-running the same command after an
interruption resumes it.

Scene parameters: ``--spp``, ``--resolution`` and ``--amplitude`` set the
scene's ``$spp``, ``$res_w``/``$res_h`` and ``$amplitude`` (the scene must
declare them with ``<default>`` tags, as ``scenes/skin_chart.xml`` does);
``--param NAME=VALUE`` sets any other declared parameter (e.g. a head
template's ``mesh``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from skinrender.render.job import render_scene_file

__all__ = ["add_sequence_options", "add_render_parser", "run_render"]


def add_sequence_options(p: argparse.ArgumentParser, *, spp: int | None = None, resolution: str | None = None,
                         amplitude_help: str = "relative blood change per unit pulse (scene $amplitude)") -> None:
    """The sequence options `render` and `render-avatar` share (frames, rate, pulse, sampling, mode, variant)."""
    p.add_argument("--frames", type=int, default=90, help="number of frames (default 90)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate in frames per second (default 30)")
    p.add_argument("--bpm", type=float, default=72.0, help="heart rate in beats per minute (default 72)")
    p.add_argument("--waveform", default="data", help="pulse waveform: data (default), sine or a .csv recording")
    p.add_argument("--spp", type=int, default=spp,
                   help=f"samples per pixel (default {spp})" if spp else "samples per pixel (scene $spp)")
    p.add_argument("--resolution", default=resolution,
                   help=f"film size WIDTHxHEIGHT (default {resolution})" if resolution else
                   "film size WIDTHxHEIGHT (scene $res_w, $res_h)")
    p.add_argument("--amplitude", type=float, default=None, help=amplitude_help)
    p.add_argument("--seed", type=int, default=0, help="sampler seed, the same for every frame (default 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--fast", dest="mode", action="store_const", const="fast",
                   help="one primal + one forward derivative, frames synthesised (default)")
    g.add_argument("--exact", dest="mode", action="store_const", const="exact", help="render every frame")
    p.set_defaults(mode="fast")
    p.add_argument("--variant", default=None, help="Mitsuba variant (default: cuda_ad_spectral > llvm_ad_spectral)")
    p.add_argument("--overwrite", action="store_true", help="replace a sequence already in the output folder")


def add_render_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``render`` sub-command to an ``argparse`` sub-parsers object; returns its parser."""
    p = subparsers.add_parser(
        "render", help="render a pulsing spectral skin scene to a multichannel EXR sequence",
        description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="Mitsuba 3 scene XML (e.g. scenes/skin_chart.xml)")
    p.add_argument("-o", "--output", required=True, help="output folder for frame_NNNNN.exr and sequence.json")
    add_sequence_options(p)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene <default> parameter (repeatable)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(func=run_render)
    return p


def run_render(args: argparse.Namespace) -> int:
    """Run ``skinrender render`` from parsed arguments; returns the exit status (0)."""
    sidecar = render_scene_file(
        Path(args.scene), Path(args.output), frames=args.frames, fps=args.fps, bpm=args.bpm,
        waveform=args.waveform, spp=args.spp, resolution=args.resolution, amplitude=args.amplitude,
        seed=args.seed, mode=args.mode, variant=args.variant, params=args.param, overwrite=args.overwrite,
        progress=args.progress)
    n = sidecar["n_frames"]
    print(f"{n} frames ({sidecar['parameters']['mode']}, {sidecar['parameters']['spp']} spp, "
          f"{sidecar['parameters']['resolution'][0]}x{sidecar['parameters']['resolution'][1]}) in {args.output}")
    return 0



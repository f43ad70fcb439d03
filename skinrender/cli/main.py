"""The ``skinrender`` command line.

Every subcommand prints a clear one-line error and exits with status 2 on bad
input (a :class:`~skinrender.errors.SkinrenderError`); nothing half-written is
left behind.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from skinrender import __version__
from skinrender.errors import SkinrenderError

CONDITION_HELP = (
    "original: unchanged; baseline: sine + skin segmentation + red; proposed: data waveform + learned mask + "
    "0.23/0.41/0.36; ablate-temporal|ablate-spatial|ablate-color: baseline with that one component proposed "
    "(McDuff & Nowara 2021)"
)


def _add_animation_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("pulse and appearance")
    g.add_argument("--condition", default="proposed",
                   choices=["original", "baseline", "proposed", "ablate-temporal", "ablate-spatial", "ablate-color"],
                   help=CONDITION_HELP + " (default: proposed)")
    g.add_argument("--bpm", type=float, default=72.0, help="heart rate in beats per minute, 40-180 (default 72)")
    g.add_argument("--duration", type=float, default=10.0, help="clip length in seconds for a still photo (default 10)")
    g.add_argument("--fps", type=float, default=30.0, help="frame rate for a still photo (videos keep theirs; default 30)")
    amp = g.add_mutually_exclusive_group()
    amp.add_argument("--gamma", type=float, default=None,
                     help="the paper's tuning parameter, code values per unit pulse std per unit weight (default 0.15)")
    amp.add_argument("--green-pp-percent", type=float, default=None, metavar="P",
                     help="set the amplitude physically: peak-to-peak change of green at mask 1, in %% of its value")
    g.add_argument("--mask", default=None, metavar="learned|skin|uniform|FILE",
                   help="override the condition's perfusion mask (FILE: greyscale PNG/EXR/NPY)")
    g.add_argument("--waveform", default=None, metavar="data|sine|FILE.csv",
                   help="override the condition's pulse waveform (CSV with time and value columns)")
    g.add_argument("--color", default=None, metavar="proposed|red|physical|R,G,B",
                   help="override the condition's colour weights")
    g.add_argument("--skin-type", default="auto", help="physical colour: auto or Fitzpatrick I..VI")
    g.add_argument("--illuminant", default="D65", help="physical colour: illuminant (D65, A, LED, F2)")
    g.add_argument("--sensor", default="srgb", help="physical colour: sensor (srgb or a camera)")
    g.add_argument("--hrv-sd-ms", type=float, default=0.0, help="beat-to-beat variability, RR standard deviation in ms")
    g.add_argument("--respiration-bpm", type=float, default=None, help="breaths per minute for respiratory sinus arrhythmia")
    g.add_argument("--rsa-depth", type=float, default=0.0, help="RSA depth: relative RR modulation (e.g. 0.05)")
    g.add_argument("--space", default="srgb", choices=["srgb", "linear"],
                   help="add the change to sRGB-encoded values (default, as the paper) or in linear light")
    g.add_argument("--seed", type=int, default=0, help="seed for variability and dither (default 0)")
    o = p.add_argument_group("output")
    o.add_argument("--frame-format", default="png16", choices=["png16", "png8", "exr"],
                   help="for a folder OUTPUT: 16-bit PNG (default), 8-bit PNG (dithered) or linear float EXR")
    o.add_argument("--lossy", action="store_true", help="with .mp4: lossy H.264 (warns; destroys most of the pulse)")
    o.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    o.add_argument("--quiet", action="store_true", help="no progress bar")


def _options(args):
    from skinrender.post.animate import AnimateOptions

    return AnimateOptions(
        condition=args.condition, heart_rate_bpm=args.bpm, duration_s=args.duration, fps=args.fps,
        gamma=args.gamma, green_pp_percent=args.green_pp_percent, mask=args.mask, waveform=args.waveform,
        color=args.color, seed=args.seed, space=args.space, hrv_sd_ms=args.hrv_sd_ms,
        respiration_rate_bpm=args.respiration_bpm, rsa_depth=args.rsa_depth, frame_format=args.frame_format,
        lossy=args.lossy, overwrite=args.overwrite, skin_type=args.skin_type, illuminant=args.illuminant,
        sensor=args.sensor,
    )


def cmd_animate(args) -> int:
    from skinrender.post.animate import animate

    side = animate(args.input, args.output, _options(args), progress=not args.quiet)
    amp = (f"gamma {side['gamma']:.4g}" if side["gamma"] is not None else
           f"physical colour for skin type {side['color']['skin_type']} under {side['color']['illuminant']}")
    print(f"wrote {args.output}: {side['n_frames']} frames at {side['fps']:g} fps, condition {side['condition']}, "
          f"{side['heart_rate_bpm'] or 0:g} BPM, {amp} (green {side['green_pp_percent']:.3g} % peak-to-peak at mask 1)")
    return 0


def cmd_weights(args) -> int:
    from skinrender.analysis import weights as W

    if args.rendered and args.bundle:
        from skinrender.analysis.weight_check import rendered_avatar_weight_check

        r = rendered_avatar_weight_check(args.bundle, spp=args.spp)
        if args.json:
            print(json.dumps(r, indent=2))
            return 0
        print(f"rendered avatar {r['bundle']} ({r['resolution'][0]}x{r['resolution'][1]}, {r['spp']} spp, camera "
              f"{r['camera']}, light {r['light']}), pulse {r['pulse_low']:+g} -> {r['pulse_high']:+g}, "
              f"{r['skin_pixels']} skin pixels; one gamma fitted: {r['fitted_gamma_code_values']:.3g} code values")
        print("type | pixels | angle to paper triple, median / 90th pct (deg) | magnitude error, one gamma (median)")
        for x in r["rows"]:
            print(f"{x['skin_type']:>4} | {x['pixels']} | {x['angle_vs_paper_encoded_deg_median']:.1f} / "
                  f"{x['angle_vs_paper_encoded_deg_p90']:.1f} | {100 * x['magnitude_error_with_global_gamma_median']:+.0f} %")
        return 0
    if args.rendered:
        from skinrender.analysis.weight_check import rendered_weight_check

        r = rendered_weight_check(spp=args.spp)
        if args.json:
            print(json.dumps(r, indent=2))
            return 0
        print(f"rendered skin chart ({r['scene']}, {r['resolution'][0]}x{r['resolution'][1]}, {r['spp']} spp, "
              f"{r['variant']}), pulse {r['pulse_low']:+g} -> {r['pulse_high']:+g}, amplitude {r['amplitude']:g}; "
              f"one gamma fitted over all skin: {r['fitted_gamma_code_values']:.3g} code values")
        print("type | image dC/sum (lin) | model dC/sum (lin) | image-vs-model deg | vs paper deg (encoded, median) "
              "| magnitude error, one gamma")
        for x in r["rows"]:
            f3 = lambda v: "/".join(f"{t:.3f}" for t in v)  # noqa: E731
            print(f"{x['skin_type']:>4} | {f3(x['image_weights_linear'])} | {f3(x['model_weights_linear'])} | "
                  f"{x['angle_image_vs_model_linear_deg']:.2f} | {x['angle_vs_paper_encoded_deg_median']:.1f} | "
                  f"{100 * x['magnitude_error_with_global_gamma']:+.0f} %")
        return 0
    if args.table:
        if not args.output:
            raise SkinrenderError("--table needs -o DIR for the report folder")
        res = W.write_report(args.output, overwrite=args.overwrite)
        print(f"wrote {res['dir']}: " + ", ".join(Path(f).name for f in res["files"]))
        return 0
    skin = args.skin_type
    if skin.lower() == "auto":
        raise SkinrenderError("--skin-type auto needs a photo; give I..VI or a melanin volume fraction such as 0.05")
    try:
        skin = float(skin)
    except ValueError:
        skin = skin.upper()
    from skinrender.optics.skin_colour import pulsatile_colour

    r = pulsatile_colour(skin, illuminant=args.illuminant, sensor=args.sensor, blood_fraction=args.blood,
                           so2=args.so2, amplitude=args.amplitude)
    if args.json:
        r = {k: v for k, v in r.items() if k != "spectra"}
        print(json.dumps(r, indent=2))
        return 0
    lin, enc = r["linear"], r["encoded"]

    def v(x):
        return "(" + ", ".join(f"{float(t):+.4g}" for t in x) + ")"

    print(f"skin type {r['skin_type']} (melanin {r['melanin_fraction']:.3f}, blood {r['blood_fraction']:.3f}, "
          f"so2 {r['so2']:.2f}), {r['illuminant']}, sensor {r['sensor']}")
    print(f"pipeline: {r['pipeline']}")
    print(f"pulse: +{100 * r['amplitude']:.1f} % dermal blood (arterial so2 {r['so2_arterial']:.2f})")
    for name, f in (("linear", lin), ("sRGB-encoded", enc)):
        print(f"[{name}]")
        print(f"  steady R,G,B          {v(f['steady'])}")
        print(f"  change R,G,B          {v(f['change'])}   darker: {f['darker']}")
        print(f"  change, sum 1         {v(f['additive_weights'])}   angle to paper 0.23/0.41/0.36: "
              f"{f['angle_additive_vs_paper_deg']:.1f} deg")
        print(f"  relative, unit length {v(f['relative_unit'])}   angle to paper 0.39/0.70/0.60: "
              f"{f['angle_relative_vs_paper_deg']:.1f} deg, to PBV: {f['angle_relative_vs_pbv_deg']:.1f} deg")
        print(f"  |change| in percent   {v(f['amplitude_percent'])}")
    print(f"  8-bit code values (mid exposure) {v(enc['code_values_8bit'])}")
    return 0


def cmd_stimuli(args) -> int:
    from skinrender.post.stimuli import write_stimuli

    rates = [float(x) for x in args.bpm.split(",")]
    index = write_stimuli(args.input, args.output, heart_rates_bpm=rates, duration_s=args.duration, fps=args.fps,
                          overwrite=args.overwrite, progress=not args.quiet, seed=args.seed)
    print(f"wrote {len(index['clips'])} clips to {args.output} (index.json)")
    return 0


def cmd_perfusion(args) -> int:
    from skinrender.io.atomic import check_output_path
    from skinrender.post.masks import make_mask, save_mask_png16
    from skinrender.io.media import open_source

    out = check_output_path(args.output, args.overwrite)
    src = open_source(args.image)
    mask, info = make_mask(args.method, src.first_frame / 255.0)
    save_mask_png16(out, mask)
    if args.figure:
        from skinrender.post.mask_figure import mask_heatmap_figure

        mask_heatmap_figure(src.first_frame / 255.0, mask, args.figure, title=f"{args.method} perfusion mask")
    print(f"wrote {out} ({args.method} mask, mean {mask.mean():.3f}, 16-bit PNG)")
    return 0


def cmd_observe(args) -> int:
    from skinrender.analysis.observer import observe_video

    r = observe_video(args.video, model=args.model, seed=args.seed)
    print(json.dumps(r, indent=2) if args.json else
          f"{r['model']}: heart rate {r['heart_rate_bpm']:.1f} BPM, signal-quality index {r['sqi']:.2f}")
    return 0


def cmd_demo(args) -> int:
    from skinrender.demo import run_demo

    run_demo(args.output, overwrite=args.overwrite, progress=not args.quiet, render=not args.no_render,
             observe=not args.no_observer)
    return 0


def cmd_build_lut(args) -> int:
    from skinrender.optics.lut import build_lut

    lut = build_lut(args.output, fast=args.fast, progress=not args.quiet)
    print(f"built skin look-up table: {lut.reflectance.shape} (wavelength x melanin x blood x so2)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="skinrender",
        description="Give faces a pulse: physiologically grounded blood flow on photos, videos and 3-D avatars.",
        epilog="Units and conventions: see README.md. Each subcommand has its own --help.",
    )
    ap.add_argument("--version", action="version", version=f"skinrender {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("animate", help="animate blood flow on a photo or a video (Warm Bodies technique)",
                       description="Turn a photo or a video into a clip with a pulse. INPUT: an image or a video. "
                       "OUTPUT: a video file (.mkv = lossless 16-bit FFV1, .mp4 = H.264 qp 0, 8-bit) or a folder for "
                       "a frame sequence. Writes OUTPUT's ground-truth sidecar (.json) and mask (.mask.png) beside it.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("-o", "--output", required=True, metavar="OUTPUT")
    _add_animation_options(p)
    p.set_defaults(func=cmd_animate)

    p = sub.add_parser("stimuli", help="write the paper's full stimulus set: every condition at each heart rate")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("-o", "--output", required=True, metavar="DIR")
    p.add_argument("--bpm", default="60,90,120", help="comma-separated heart rates (default 60,90,120)")
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_stimuli)

    p = sub.add_parser("perfusion", help="compute a perfusion mask for a photo",
                       description="Write the perfusion mask of IMAGE as a 16-bit greyscale PNG.")
    p.add_argument("image", metavar="IMAGE")
    p.add_argument("-o", "--output", required=True, metavar="MASK.png")
    p.add_argument("--method", default="learned", help="learned (TS-CAN attention, default), skin or uniform")
    p.add_argument("--figure", default=None, metavar="FIG.png", help="also write a heat map of the mask over the face")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_perfusion)

    p = sub.add_parser("observe", help="run an rPPG network trained on real people on a clip",
                       description="Estimate heart rate and signal quality of a clip with one of open-rppg's "
                       "pretrained networks (the outside observer).")
    p.add_argument("video", metavar="VIDEO|DIR")
    p.add_argument("--model", default="EfficientPhys.rlap",
                   help="open-rppg network: EfficientPhys.rlap (default), FacePhys.rlap, PhysFormer.rlap, PhysNet.rlap, ...")
    p.add_argument("--seed", type=int, default=0, help="seed of the 8-bit dither")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_observe)

    p = sub.add_parser("demo", help="run the main job on scikit-image's astronaut photo (and a rendered skin chart)")
    p.add_argument("-o", "--output", default="demo_out", metavar="DIR")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--no-render", action="store_true", help="skip the Mitsuba skin-chart sequence")
    p.add_argument("--no-observer", action="store_true", help="skip the rPPG outside-observer check")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("weights", help="physical colour weights of the pulse per skin type, light and sensor",
                       description="Compute, from the spectral skin model (the same look-up table the renderer uses), "
                       "each channel's steady value and pulse-induced change, in the paper's additive form and as "
                       "relative changes, with angles to the paper's vectors and to the PBV signature. --table writes "
                       "a report (markdown table and plots) over all skin types, illuminants and sensors.")
    p.add_argument("--skin-type", default="II", help="Fitzpatrick I..VI or a melanin volume fraction (default II)")
    p.add_argument("--illuminant", default="D65", help="D65 (default), A, LED (CIE LED-B3), FL2, or a colour-science name")
    p.add_argument("--sensor", default="srgb", help="srgb (CIE 1931 -> linear sRGB, CAT02 to D65; default), nikon, sigma")
    p.add_argument("--blood", type=float, default=0.01, help="dermal blood volume fraction (default 0.01)")
    p.add_argument("--so2", type=float, default=0.75, help="baseline oxygen saturation (default 0.75)")
    p.add_argument("--amplitude", type=float, default=0.01,
                   help="relative blood change per unit pulse std (default 0.01, the skin BSDF's)")
    p.add_argument("--json", action="store_true", help="print every figure as JSON")
    p.add_argument("--table", action="store_true", help="write the full report to -o DIR")
    p.add_argument("--rendered", action="store_true",
                   help="check on rendered images: the skin chart at two pulse values vs eqs. (1)-(3) and the model")
    p.add_argument("--spp", type=int, default=64, help="samples per pixel for --rendered (default 64)")
    p.add_argument("--bundle", default=None, metavar="BUNDLE.json",
                   help="with --rendered: check a scan avatar (render-avatar at diastole and systole) instead of the chart")
    p.add_argument("-o", "--output", default=None, metavar="DIR")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_weights)

    p = sub.add_parser("build-lut", help="(re)build the cached spectral skin reflectance look-up table")
    p.add_argument("-o", "--output", default=None, metavar="FILE.npz", help="default: the cache location")
    p.add_argument("--fast", action="store_true", help="coarse grid (for tests)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_build_lut)

    from skinrender.cli.avatar import add_avatar_parsers

    add_avatar_parsers(sub)
    try:
        from skinrender.cli.render import add_render_parser

        add_render_parser(sub)
    except ImportError:  # pragma: no cover - render side not installed
        pass
    return ap


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"skinrender: warning: {message}", file=sys.stderr)


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not getattr(args, "command", None):
        ap.print_help()
        return 1
    warnings.showwarning = _show_warning
    try:
        return int(args.func(args) or 0)
    except SkinrenderError as exc:
        print(f"skinrender: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("skinrender: interrupted; no partial output was kept", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

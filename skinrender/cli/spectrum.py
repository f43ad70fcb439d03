"""The ``fit-spectrum`` subcommand: measured skin reflectance spectra (a CSV file) -> the layer model's parameters
(:mod:`skinrender.optics.spectrum_fit`).

The CSV file: a header row, then one row per wavelength; the first column is the wavelength in nm, every further
column one reflectance spectrum (its header cell is the spectrum's name); comma-separated; lines starting with ``#``
and blank lines are skipped.  Reflectance is a fraction in [0, 1] (``--percent``: in percent).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from skinrender.cli.options import RAW, add_overwrite
from skinrender.errors import SkinrenderError
from skinrender.optics.spectrum_fit import GEOMETRIES

__all__ = ["add_spectrum_parsers", "read_spectrum_csv", "MAX_CSV_BYTES"]

#: Largest spectrum CSV (bytes): 1000 wavelengths x 1000 spectra of 7-character values are 8 MB.
MAX_CSV_BYTES = 64 << 20

#: What each figure of a row is, as written into the --json file.
UNITS = {
    "wavelength_nm": "nm",
    "melanin_fraction": "epidermal melanin volume fraction (0-1)",
    "blood_fraction": "dermal blood volume fraction (0-1)",
    "so2": "blood oxygen saturation (0-1)",
    "melanin_exponent": "exponent b of the melanosome absorption 519 (lambda / 500 nm)^-b cm^-1 (dimensionless; "
                        "population value 3.5, Jacques 2013 Eq. 8)",
    "fitzpatrick_type": "Fitzpatrick type whose model melanin is nearest the fitted melanin "
                        "(skinrender.optics.skin_colour.fitzpatrick_from_melanin)",
    "delta_e_2000": "CIEDE2000 between measured and fitted spectrum, D65, CIE 1931 2-degree observer",
    "rms": "root-mean-square difference between measured and fitted spectrum, in reflectance (0-1)",
    "reflectance": "fraction (0-1)",
}

EXAMPLE = """\
example:
  skinrender fit-spectrum example_skin_spectrum.csv      (the example shipped with skinrender)
  skinrender fit-spectrum my_spectra.csv --percent --geometry sce --json fit.json

CSV format (comma-separated; lines starting with # are comments):
  wavelength_nm,forearm,cheek
  400,0.1025,0.0364
  410,0.0929,0.0353
  ...
first column: wavelength in nm (covering 400-700 nm, within 360-830 nm, increasing);
each further column: one reflectance spectrum named by its header cell, as a fraction in [0, 1]
(--percent: in percent)."""


def _cells(line: str, columns: int | None = None) -> list[str]:
    """The stripped cells of one CSV line; empty cells at the end are dropped (spreadsheet exports end rows with
    commas) from the header and, in data rows, beyond the header's ``columns``."""
    cells = [c.strip() for c in next(csv.reader([line]))]
    while cells and not cells[-1] and (columns is None or len(cells) > columns):
        cells.pop()
    return cells


def _number(text: str, where: str) -> float:
    if not text:
        raise SkinrenderError(f"{where} is empty; every spectrum needs a value at every wavelength")
    try:
        value = float(text)
    except ValueError:
        raise SkinrenderError(f"{where}: '{text[:40]}' is not a number; fix the cell (the first column is the "
                              "wavelength in nm, the others reflectance)") from None
    if not math.isfinite(value):
        raise SkinrenderError(f"{where}: '{text[:40]}' is not a finite number; give a measured value")
    return value


def _check_header(header: list[str], where: str) -> None:
    if len(header) < 2:
        raise SkinrenderError(f"{where}: one column only; give the wavelength column and at least one spectrum "
                              "column, separated by commas")
    try:
        [float(c) for c in header]
    except ValueError:
        pass
    else:
        raise SkinrenderError(f"{where}: the first row holds numbers, not names; add a header row such as "
                              "'wavelength_nm,forearm'")
    names = header[1:]
    for j, name in enumerate(names, start=2):
        if not name:
            raise SkinrenderError(f"{where}: column {j} has no name; name every spectrum column in the header")
        if names.count(name) > 1:
            raise SkinrenderError(f"{where}: the column name '{name}' appears twice; give every spectrum its own "
                                  "name")


def read_spectrum_csv(path, *, percent: bool = False):
    """``(names, wavelength_nm (W,), reflectance (N, W))`` from a spectrum CSV file (module docstring).

    Every problem of the file is a one-line :class:`~skinrender.errors.SkinrenderError` naming the file and,
    where there is one, the line; the spectra's range and values are then checked by
    :func:`skinrender.optics.spectrum_fit.check_spectrum`.
    """
    import numpy as np

    path = Path(path)
    if not path.exists():
        raise SkinrenderError(f"spectrum file '{path}' not found; check the path")
    if not path.is_file():
        raise SkinrenderError(f"'{path}' is not a file; give a CSV file of spectra")
    if path.stat().st_size > MAX_CSV_BYTES:
        raise SkinrenderError(f"spectrum file '{path}' is larger than {MAX_CSV_BYTES >> 20} MiB; resample the "
                              "spectra (at most 1000 wavelengths) or split the file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise SkinrenderError(f"'{path}' is not a text (UTF-8) file; give a CSV file of spectra") from None
    header, header_line, rows = None, 0, []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            cells = _cells(line, None if header is None else len(header))
        except csv.Error as exc:
            raise SkinrenderError(f"'{path}', line {number}: {exc}; fix the line") from None
        if header is None:
            header, header_line = cells, number
            _check_header(header, f"'{path}', line {number}")
            continue
        if len(cells) != len(header):
            raise SkinrenderError(f"'{path}', line {number}: {len(cells)} values, but the header (line {header_line}) "
                                  f"has {len(header)} columns; every row needs a wavelength and one value per "
                                  "spectrum")
        rows.append([_number(c, f"'{path}', line {number}, column '{header[j] or 'wavelength'}'")
                     for j, c in enumerate(cells)])
    if not rows:
        raise SkinrenderError(f"'{path}' has no numeric data; it needs a header row (e.g. 'wavelength_nm,forearm') "
                              "and one row per wavelength")
    names = header[1:]
    data = np.array(rows, dtype=np.float64)
    wl, R = data[:, 0], data[:, 1:].T
    top = float(R.max())
    if percent:
        if top <= 1.0:
            raise SkinrenderError(f"'{path}': with --percent its largest reflectance is {top:g} %, which is "
                                  "black; the values look like fractions already: drop --percent")
        R = R / 100.0
    elif top > 1.5:
        raise SkinrenderError(f"'{path}': reflectance goes up to {top:g}, outside [0, 1]; it looks like percent: "
                              "pass --percent")
    bad = np.argwhere((R < 0) | (R > 1))
    if len(bad):
        i, w = bad[0]
        raise SkinrenderError(f"'{path}': spectrum '{names[i]}' at {wl[w]:g} nm has reflectance "
                              f"{R[i, w] * (100 if percent else 1):g}{' %' if percent else ''}, outside "
                              f"{'0-100 %' if percent else '[0, 1]'}; fix the value")
    from skinrender.optics.spectrum_fit import check_spectrum

    try:
        wl, R = check_spectrum(wl, R, names)
    except SkinrenderError as exc:
        raise SkinrenderError(f"'{path}': {exc}") from None
    return names, wl, R


def cmd_fit_spectrum(args) -> int:
    import contextlib

    from skinrender.io.outputs import check_replaceable, output_lock, prepare_output, record_output

    if not Path(args.file).exists():       # a name of the shipped examples: example_skin_spectrum
        from skinrender.render.scene import shipped_file

        args.file = str(shipped_file(args.file, ".csv", "spectrum"))
    names, wl, R = read_spectrum_csv(args.file, percent=args.percent)
    lock = contextlib.nullcontext()
    if args.json is not None:            # the output policy (skinrender.io.outputs), checked before the fit
        if not str(args.json).endswith(".json"):
            raise SkinrenderError(f"--json names the output file and must end in .json; got '{args.json}'")
        prepare_output(args.json, overwrite=args.overwrite, inputs=[args.file], what="JSON output")
        lock = output_lock(args.json)
    elif args.overwrite:
        raise SkinrenderError("--overwrite goes with --json OUT.json")

    from skinrender import __version__, interrupts
    from skinrender.io.atomic import write_json_atomic
    from skinrender.optics.layers import DEFAULT_MODEL
    from skinrender.optics.skin_colour import fitzpatrick_from_melanin
    from skinrender.optics.spectrum_fit import fit_spectra

    with lock:
        fit = fit_spectra(wl, R, model=DEFAULT_MODEL, geometry=args.geometry, refine=not args.no_refine)
        rows = [{"name": name, **fit.row(i), "fitzpatrick_type": fitzpatrick_from_melanin(fit.melanin_fraction[i])}
                for i, name in enumerate(names)]
        if args.json is not None:
            interrupts.raise_if_interrupted()       # a Ctrl-C that a library swallowed still stops the write
            check_replaceable(args.json, args.overwrite, "JSON output")       # again: the fit took time
            with interrupts.deferred():            # the file and its record: both or neither
                write_json_atomic(args.json, {
                    "command": "fit-spectrum", "skinrender_version": __version__,
                    "input": Path(args.file).name, "geometry": args.geometry,
                    "geometry_meaning": GEOMETRIES[args.geometry],
                    "percent_input": bool(args.percent), "refined": not args.no_refine,
                    "model_hash": DEFAULT_MODEL.model_hash(), "units": UNITS, "wavelength_nm": wl,
                    "spectra": [{**row, "fitted_reflectance": fit.fitted[i]} for i, row in enumerate(rows)],
                })
                record_output(args.json)
    width = max(len("spectrum"), *(len(n) for n in names))
    print(f"{'spectrum':<{width}} | melanin % | blood % | so2 % | mel. exp. | type | CIEDE2000 | RMS     "
          f"(volume fractions; mel. exp.: b of melanin absorption (lambda/500 nm)^-b, population "
          f"{DEFAULT_MODEL.melanin_exponent:g}; type: "
          f"Fitzpatrick from melanin; CIEDE2000: D65, "
          f"2 deg; RMS: reflectance; geometry {args.geometry}: {GEOMETRIES[args.geometry].split(':')[0]})")
    for r in rows:
        print(f"{r['name']:<{width}} | {100 * r['melanin_fraction']:9.2f} | {100 * r['blood_fraction']:7.2f} | "
              f"{100 * r['so2']:5.1f} | {r['melanin_exponent']:9.2f} | {r['fitzpatrick_type']:>4} | "
              f"{r['delta_e_2000']:9.2f} | {r['rms']:.4f}")
    return 0


def add_spectrum_parsers(sub) -> None:
    """Add ``fit-spectrum`` to an argparse subparsers object."""
    geometry_help = "; ".join(f"{k}: {v}" for k, v in GEOMETRIES.items())
    p = sub.add_parser(
        "fit-spectrum", formatter_class=RAW, epilog=EXAMPLE,
        help="fit measured skin reflectance spectra (CSV) with the layer model: melanin, blood, so2, melanin "
             "exponent",
        description="Invert each measured reflectance spectrum of FILE.csv to the skin layer model's parameters\n"
                    "(skinrender.optics.spectrum_fit): epidermal melanin and dermal blood volume fractions, blood\n"
                    "oxygen saturation and the melanin exponent b of the melanosome absorption 519 (lambda/500 nm)^-b\n"
                    "(melanin's spectral slope, which differs between people; the renderer's population value: 3.5).\n"
                    "Prints one line per spectrum, with the Fitzpatrick type nearest the fitted melanin, the fit's\n"
                    "CIEDE2000 (D65, CIE 1931 2-degree observer) and its spectral RMS. The first fit at a set of\n"
                    "wavelengths builds the model's table there (about 10 s for 39 wavelengths).")
    p.add_argument("file", metavar="FILE.csv", help="header row, wavelength in nm, one column per spectrum")
    p.add_argument("--percent", action="store_true", help="reflectance values are in percent (divided by 100)")
    p.add_argument("--geometry", choices=list(GEOMETRIES), default="sci",
                   help=f"measurement geometry (default sci). {geometry_help}")
    p.add_argument("--no-refine", action="store_true",
                   help="nearest grid point only; by default each spectrum is refined by least squares "
                        "(about half a second per spectrum)")
    p.add_argument("--json", default=None, metavar="OUT.json",
                   help="also write every row, the fitted spectra and the inputs (file name, geometry, model hash, "
                        "units) to OUT.json")
    add_overwrite(p, "an OUT.json skinrender wrote")
    p.set_defaults(func=cmd_fit_spectrum)

"""Sphinx configuration of skinrender's documentation site (built by scripts/build_docs.sh).

Markdown pages are read by MyST-Parser, so the text moved from the README stays Markdown; the command reference
comes from the argparse parser (sphinx-argparse, docs/_ext/cliref.py) and the API reference from the docstrings
(autodoc).
No extension fetches anything: there is no intersphinx, and the build needs no network.

Pages generated from the code when the site is built, so they cannot drift: a page holds a marker line
``<!-- generated: NAME -->`` that the ``source-read`` hook below replaces with what the code says (the layer table and
the modules by package on the architecture page, the module list of the API reference).
"""

from __future__ import annotations

import ast
import pkgutil
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs" / "_ext"))  # cliref: the parser of the command reference

import skinrender  # noqa: E402

project = "skinrender"
author = "skinrender developers"
copyright = "skinrender developers; BSD-3-Clause"
release = skinrender.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinxarg.ext",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build"]
# Single backticks are code: in pages, in docstrings and in the parser's help texts (which sphinx-argparse parses
# on their own, where a cross-reference role has nothing to resolve against).
default_role = "literal"

# MyST: headings get anchors, so [text](page.md#heading) links resolve and a broken one is a warning
# (myst.xref_missing), which -W turns into an error.
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]

# API reference: write_api_pages() below writes one page per module into api/generated/ when the build starts
# (ignored by git, rewritten when a module appears or goes); the tables of modules come from gen_api().
# ignore-module-all: constants a docstring refers to are documented even where __all__ leaves them out.
autodoc_default_options = {"members": True, "undoc-members": True, "ignore-module-all": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_ivar = True  # "Attributes" sections as fields, not a second description of dataclass fields

# Nitpicky (-n) checks every cross-reference inside skinrender. References to other packages (numpy, pathlib,
# mitsuba, builtins...) cannot resolve without intersphinx, which would need the network: those are ignored,
# references to skinrender.* are not.
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(?!skinrender\b).*"),
    # Private names (a base class shown by show-inheritance) are never documented, so they cannot resolve.
    (r"py:.*", r".*\._[^.]*$"),
]

html_theme = "alabaster"
html_title = f"skinrender {release}"
html_theme_options = {"description": "Give faces a pulse", "fixed_sidebar": True}

#: Modules the API reference leaves out, and why (docs/api/index.md says so too).
API_SKIP = {
    "skinrender.render.skin_plugin": "derives its class from the mi.BSDF of the Mitsuba variant chosen at run time, "
    "so it cannot be imported before skinrender.render.backend.set_variant() has run",
}


def layers() -> list[str]:
    """The import-linter layer contract of pyproject.toml, top to bottom."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())
    (contract,) = [c for c in conf["tool"]["importlinter"]["contracts"] if c["type"] == "layers"]
    return list(contract["layers"])


def modules() -> list[str]:
    """Every module and package of skinrender, found by walking the source tree (nothing is imported)."""
    names = ["skinrender"]
    names += [m.name for m in pkgutil.walk_packages([str(ROOT / "skinrender")], "skinrender.")]
    return sorted(names)


def api_modules() -> list[str]:
    """The modules of the API reference: all but :data:`API_SKIP`."""
    return [m for m in modules() if m not in API_SKIP]


def summary(name: str) -> str:
    """The first paragraph of a module's docstring, read from its source with ast (no import)."""
    rel = ROOT.joinpath(*name.split("."))
    path = rel / "__init__.py" if rel.is_dir() else rel.with_suffix(".py")
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    first = " ".join(doc.split("\n\n", 1)[0].split())
    return first[:-1] if first.endswith("::") else first  # a paragraph that introduced a literal block


def _by_layer(mods: list[str]):
    """(layer, top-level package, its modules), top to bottom, from the contract."""
    for layer in layers():
        for top in (p.strip() for p in layer.split("|")):
            members = [m for m in mods if m == top or m.startswith(top + ".")]
            if members:
                yield layer, top, members


def _rst(lines: list[str]) -> str:
    return "```{eval-rst}\n" + "\n".join(lines) + "\n```\n"


def gen_layers() -> str:
    rows = [".. list-table::", "   :header-rows: 1", "   :widths: 4 26 70", "",
            "   * - #", "     - layer", "     - what it holds (the package's docstring)"]
    for i, layer in enumerate(layers(), 1):
        tops = [p.strip() for p in layer.split("|")]
        rows += [f"   * - {i}", "     - " + " | ".join(f"``{t.removeprefix('skinrender.')}``" for t in tops),
                 "     - " + " ".join(summary(t) for t in tops)]
    return _rst(rows)


def _module_table(members: list[str]) -> list[str]:
    rows = [".. list-table::", "   :widths: 32 68", ""]
    for m in members:
        rows += [f"   * - :mod:`{m}`", f"     - {summary(m) or '-'}"]
    return rows


def gen_modules() -> str:
    out = ["### `skinrender`\n", _rst(_module_table(["skinrender"]))]
    for _, top, members in _by_layer(modules()):
        out += [f"### `{top.removeprefix('skinrender.')}`\n", _rst(_module_table(members))]
    return "\n".join(out)


def _by_hand(name: str) -> list[str]:
    """A module autodoc cannot import, declared from its source (docstrings read with ast): its classes, so that
    references to them resolve."""
    rel = ROOT.joinpath(*name.split(".")).with_suffix(".py")
    tree = ast.parse(rel.read_text())
    lines = [f".. py:module:: {name}", "", f"{summary(name)} (Not imported here: {API_SKIP[name]}.)", ""]
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            doc = " ".join((ast.get_docstring(node) or "").split("\n\n", 1)[0].split())
            lines += [f".. py:class:: {node.name}", "", f"   {doc}", ""]
    return lines


def gen_api() -> str:
    out = ["## `skinrender`\n", _rst([*_module_table(["skinrender"]), "", ".. toctree::", "   :hidden:", "",
                                       "   generated/skinrender"])]
    for _, top, members in _by_layer(api_modules()):
        out += [f"## `{top.removeprefix('skinrender.')}`\n",
                _rst([*_module_table(members), "", ".. toctree::", "   :hidden:", "",
                      *[f"   generated/{m}" for m in members]])]
    for name in API_SKIP:
        out += [f"## `{name.removeprefix('skinrender.')}` (declared by hand)\n", _rst(_by_hand(name))]
    return "\n".join(out)


GENERATORS = {"layers": gen_layers, "modules": gen_modules, "api": gen_api}


def write_api_pages(app) -> None:
    """One page per module under api/generated/, each an automodule of the module's documented members."""
    out = Path(app.srcdir) / "api" / "generated"
    out.mkdir(parents=True, exist_ok=True)
    want = {f"{m}.rst": f"{m}\n{'=' * len(m)}\n\n.. automodule:: {m}\n" for m in api_modules()}
    for old in out.glob("*.rst"):
        if old.name not in want:
            old.unlink()
    for name, text in want.items():
        path = out / name
        if not path.exists() or path.read_text() != text:  # unchanged pages keep their time: incremental builds
            path.write_text(text)


def _fill(app, docname, source):
    text = source[0]
    for name, fn in GENERATORS.items():
        marker = f"<!-- generated: {name} -->"
        if marker in text:
            text = text.replace(marker, fn())
    source[0] = text


def _always_reread(app, env, added, changed, removed):
    """Pages with a generated part are read again on every build: what they say comes from pyproject.toml and the
    source tree, which Sphinx does not watch (autodoc pages record their module files as dependencies themselves)."""
    return [name for name in env.found_docs if name in ("architecture", "api/index")]


def setup(app):
    app.connect("builder-inited", write_api_pages)
    app.connect("source-read", _fill)
    app.connect("env-get-outdated", _always_reread)
    return {"parallel_read_safe": True}

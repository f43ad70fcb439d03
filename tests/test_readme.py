"""The README and the documentation site say what the code does: short README, commands that exist, links that
resolve, figures produced by the script named next to them, references generated from the code."""

from __future__ import annotations

import importlib.util
import re
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
PAGES = sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)

#: The two commands of the README, exactly: CI (.ci/run) runs the second.
DEMO_COMMAND = "bash scripts/setup.sh && .venv/bin/skinrender demo -o demo_out"
TEST_COMMAND = "bash scripts/setup.sh && .venv/bin/python -m pytest"
QUICK_TIER = '-m pytest -m "not slow"'
README_MAX_LINES = 250


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cliref():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        yield _load("cliref", DOCS / "_ext" / "cliref.py")
    finally:
        sys.path.remove(str(DOCS / "_ext"))


def _strip_fences(text: str) -> str:
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def github_slug(heading: str) -> str:
    """The anchor GitHub (and MyST) give a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    return {github_slug(m) for m in re.findall(r"^#{1,6} +(.+?) *$", _strip_fences(path.read_text()), re.M)}


def links(path: Path) -> list[str]:
    """Relative Markdown link targets of a page (no URLs, no mail), outside code."""
    text = re.sub(r"`[^`\n]*`", "", _strip_fences(path.read_text()))
    return [t for t in re.findall(r"\]\(([^)\s]+)\)", text) if not re.match(r"[a-z]+:", t)]


# --------------------------------------------------------------------------- README


def test_readme_is_short_and_keeps_the_two_commands_and_both_tiers():
    text = README.read_text()
    assert len(text.splitlines()) <= README_MAX_LINES
    assert DEMO_COMMAND in text and TEST_COMMAND in text
    assert QUICK_TIER in text, "the README documents the quick test tier"
    assert "## Data and licences" in text


def test_readme_names_every_command_of_the_parser(cliref):
    text = README.read_text()
    ap = cliref.build_parser()
    groups = {c.rsplit(" ", 1)[0] for c in cliref.commands(ap) if " " in c}
    for command in cliref.commands(ap):
        if command not in groups:
            assert f"`{command}`" in text, f"README's command table lacks {command}"


def test_readme_layers_are_the_import_linter_contract():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())
    (contract,) = [c for c in conf["tool"]["importlinter"]["contracts"] if c["type"] == "layers"]
    want = [" | ".join(p.strip().removeprefix("skinrender.") for p in layer.split("|")) for layer in contract["layers"]]
    section = README.read_text().split("## Layers", 1)[1]
    block = re.search(r"^```\n(.*?)^```", section, re.S | re.M).group(1)
    assert block.split("\n")[:-1] == want


@pytest.mark.parametrize("page", [README, *PAGES], ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    """Every relative link of the README and of a docs page names a file that exists, and its #anchor a heading there
    (the Sphinx build checks the same with MyST; this also holds the README, which the site does not include)."""
    for target in links(page):
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        assert dest.exists(), f"{page.name}: {target} does not exist"
        if anchor and dest.suffix == ".md":
            assert anchor in anchors(dest), f"{page.name}: {target}: no heading with that anchor"


# --------------------------------------------------------------------------- the site


def test_command_reference_documents_the_programs_own_parser(cliref):
    """The command reference is sphinx-argparse over cliref.parser(), which is build_parser() with its terminal
    examples made reStructuredText: every command and option is there by construction."""
    page = (DOCS / "commands.md").read_text()
    directive = re.search(r"\.\. argparse::\n((?:   .*\n)+)", page).group(1)
    assert ":module: cliref" in directive and ":func: parser" in directive
    assert "nosubcommands" not in directive and ":path:" not in directive
    ours, theirs = cliref.parser(), cliref.build_parser()
    assert cliref.commands(ours) == cliref.commands(theirs)

    def options(ap):
        out = {}
        for p in cliref._parsers(ap):
            out[p.prog] = sorted(s for a in p._actions for s in a.option_strings)
        return out

    assert options(ours) == options(theirs)


def test_to_rst_makes_indented_examples_literal(cliref):
    text = "Merge *.csv files.\n\nexample:\n  skinrender study analyze a/ -o r/\n  skinrender x \\\n      --y\nmore"
    assert cliref.to_rst(text) == ("Merge \\*.csv files.\n\nexample::\n\n  skinrender study analyze a/ -o r/\n"
                                   "  skinrender x \\\n      --y\n\nmore")


def test_api_reference_and_architecture_are_generated_from_the_code():
    conf = (DOCS / "conf.py").read_text()
    assert "<!-- generated: api -->" in (DOCS / "api" / "index.md").read_text()
    arch = (DOCS / "architecture.md").read_text()
    assert "<!-- generated: layers -->" in arch and "<!-- generated: modules -->" in arch
    # the only module left to be declared by hand is the one that cannot be imported without a Mitsuba variant
    assert re.search(r"API_SKIP = \{\n    \"skinrender\.render\.skin_plugin\"", conf)


def test_promises_keep_their_numbered_guarantees():
    text = (DOCS / "promises.md").read_text()
    numbers = [int(n) for n in re.findall(r"^(\d+)\. \*\*", text, re.M)]
    assert numbers == list(range(1, len(numbers) + 1)) and len(numbers) >= 7
    for title in ("Bad input", "Nothing half-written", "Checked before work", "`--overwrite` replaces only",
                  "One writer per output", "Ground truth that cannot lie", "No network at run time"):
        assert f"**{title}" in text, title


def test_scripts_named_next_to_figures_exist():
    """Every benchmarks/, scripts/ and tests/ file the README or a docs page names exists (a test may have moved into
    a folder of tests/ mirroring the package)."""
    names = set()
    for page in [README, *PAGES]:
        names |= set(re.findall(r"\b((?:benchmarks|scripts|tests)/[\w/]+\.(?:py|sh))\b", page.read_text()))
    assert names
    for name in sorted(names):
        if name.startswith("tests/"):
            assert (ROOT / name).exists() or any((ROOT / "tests").rglob(Path(name).name)), name
        else:
            assert (ROOT / name).exists(), name


@pytest.mark.slow
def test_validation_weights_section_is_generated():
    """The colour-weight tables of the validation report are `skinrender weights --table`'s, not typed in."""
    mod = _load("update_docs", ROOT / "scripts" / "update_docs.py")
    page = mod.PAGE.read_text()
    assert mod.render(page, mod.weights_section()) == page, "run python scripts/update_docs.py"

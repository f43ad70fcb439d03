"""The parser the command reference documents: ``skinrender.cli.main.build_parser()`` itself.

sphinx-argparse reads the parser's descriptions and epilogs as reStructuredText. skinrender writes them for a
terminal (``RawDescriptionHelpFormatter``: an ``example:`` line, then indented command lines), so :func:`parser`
hands over the same parser with those texts turned into reStructuredText: an indented run of lines becomes a literal
block, and ``*`` and ``|`` outside literals are escaped. Nothing else changes, so every command, option, default and
help text is the program's own.
"""

from __future__ import annotations

import argparse
import re

from skinrender.cli.main import build_parser

_INLINE_LITERAL = re.compile(r"(``.*?``)")


def _escape(line: str) -> str:
    parts = _INLINE_LITERAL.split(line)
    return "".join(p if p.startswith("``") else re.sub(r"([*|])", r"\\\1", p) for p in parts)


def to_rst(text: str | None) -> str | None:
    """A terminal-formatted description or epilog as reStructuredText (indented runs become literal blocks)."""
    if not text:
        return text
    out: list[str] = []
    in_block = False
    for line in text.splitlines():
        indented = line[:1].isspace() and line.strip() != ""
        if indented and not in_block:
            prev = next((i for i in range(len(out) - 1, -1, -1) if out[i].strip()), None)
            if prev is not None and out[prev].rstrip().endswith(":") and not out[prev].rstrip().endswith("::"):
                out[prev] = out[prev].rstrip() + ":"
            else:
                out.append("::")
            out.append("")
            in_block = True
        elif not indented and in_block and line.strip():
            out.append("")
            in_block = False
        out.append(line if in_block else _escape(line))
    return "\n".join(out)


def _parsers(ap: argparse.ArgumentParser):
    yield ap
    for action in ap._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases share a parser
                yield from _parsers(sub)


def commands(ap: argparse.ArgumentParser | None = None) -> list[str]:
    """Every command path of the parser (``["animate", ..., "dataset build", ...]``), in the parser's order."""
    ap = ap or build_parser()
    out = []

    def walk(p, prefix):
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    out.append(f"{prefix}{name}")
                    walk(sub, f"{prefix}{name} ")

    walk(ap, "")
    return out


def parser() -> argparse.ArgumentParser:
    """skinrender's parser, its descriptions and epilogs in reStructuredText."""
    ap = build_parser()
    for p in _parsers(ap):
        p.description = to_rst(p.description)
        p.epilog = to_rst(p.epilog)
    return ap

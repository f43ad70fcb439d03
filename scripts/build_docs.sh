#!/usr/bin/env bash
# Build the documentation site into docs/_build/html/ with every warning an error:
#   - sphinx-build -W --keep-going -n: warnings fail the build (all of them reported first); -n (nitpicky) fails on
#     every cross-reference to skinrender that does not resolve (docs/conf.py ignores only other packages' names,
#     which would need intersphinx and the network);
#   - MyST reports a broken internal Markdown link or #anchor as a warning (myst.xref_missing), so -W fails on it;
#   - docutils messages that bypass Sphinx's logger (sphinx-argparse parses the parser's help texts on its own) are
#     caught in the log and in the HTML (class="system-message").
# Nothing is fetched: no intersphinx, no linkcheck. Installs the docs extra of pyproject.toml into .venv if missing.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
if [ ! -x "$PY" ]; then
  echo "build_docs: no .venv; run bash scripts/setup.sh first" >&2
  exit 2
fi
if ! "$PY" -c "import sphinx, myst_parser, sphinxarg" 2>/dev/null; then
  echo "build_docs: installing the docs extra into .venv"
  mapfile -t REQS < <("$PY" -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["docs"]))')
  "$PY" -m pip install -q --disable-pip-version-check "${REQS[@]}"
fi
OUT=docs/_build/html
LOG=docs/_build/sphinx.log
mkdir -p docs/_build
start=$(date +%s)
status=0
"$PY" -m sphinx -W --keep-going -n -b html docs "$OUT" "$@" 2>&1 | tee "$LOG" || status=$?
if grep -nE '\((INFO/1|WARNING/2|ERROR/3|SEVERE/4)\)' "$LOG" >&2; then
  echo "build_docs: docutils reported the problems above" >&2
  status=1
fi
if grep -rl 'class="system-message"' "$OUT" >&2 2>/dev/null; then
  echo "build_docs: the pages above show docutils error boxes" >&2
  status=1
fi
echo "build_docs: $( [ "$status" -eq 0 ] && echo ok || echo FAILED ) in $(( $(date +%s) - start )) s; open $OUT/index.html"
exit "$status"

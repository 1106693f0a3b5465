#!/usr/bin/env bash
# Builds the book into site/ (open site/book/index.html): the generated parameter tables
# and target pages are checked against the code first, then MkDocs builds strictly, so a stale table, a
# broken link or a missing anchor fails. Installs the pinned toolchain into .venv-docs
# (or $PROBRL_DOCS_VENV); $PROBRL names a built `probrl` binary to check the tables with.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${PROBRL_DOCS_VENV:-.venv-docs}"
if ! "$venv/bin/python" -c "import mkdocs" 2>/dev/null; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet -r docs/requirements.txt
PROBRL=${PROBRL:-}
if [ -z "$PROBRL" ]; then
  cargo build --quiet --locked -p probrl-cli
  PROBRL="${CARGO_TARGET_DIR:-target}/debug/probrl"
fi
"$PROBRL" docs parameters --check
"$PROBRL" docs targets --check
# (Not --quiet: MkDocs then stops counting warnings, and strict mode passes them.)
log=$(mktemp)
if ! NO_MKDOCS_2_WARNING=1 "$venv/bin/mkdocs" build --strict "$@" >"$log" 2>&1; then
  grep -v "^INFO\|^  - " "$log" >&2
  rm -f "$log"
  exit 1
fi
rm -f "$log"
echo "book: site/book/index.html"

#!/usr/bin/env bash
# Builds the book into site/ (open site/book/index.html): the generated parameter tables
# are checked against the code first, then MkDocs builds strictly, so a stale table, a
# broken link or a missing anchor fails. Installs the pinned toolchain into .venv-docs.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv-docs/bin/mkdocs ]; then
  python3 -m venv .venv-docs
  .venv-docs/bin/pip install --quiet -r docs/requirements.txt
fi
PROBRL=${PROBRL:-}
if [ -z "$PROBRL" ]; then
  cargo build --quiet --locked -p probrl-cli
  PROBRL="${CARGO_TARGET_DIR:-target}/debug/probrl"
fi
"$PROBRL" docs parameters --check
NO_MKDOCS_2_WARNING=1 .venv-docs/bin/mkdocs build --strict --quiet "$@"
echo "book: site/book/index.html"

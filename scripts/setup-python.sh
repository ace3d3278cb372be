#!/usr/bin/env bash
# Make .venv at the repository root and install scripts/requirements.txt into it.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
py="${PYTHON:-python3}"
if [ ! -x "$root/.venv/bin/python" ]; then
  "$py" -m venv "$root/.venv"
fi
"$root/.venv/bin/python" -m pip install -q --disable-pip-version-check -r "$root/scripts/requirements.txt"
# MAVProxy without its map and 3-D modules' dependencies (see requirements.txt)
"$root/.venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps "MAVProxy==1.8.75"
echo "python venv ready: $root/.venv"

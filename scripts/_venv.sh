# Shared by scripts/run and scripts/test: create .venv and install wristjax (+ extras) once.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
EXTRAS=${1:-}
stamp=".venv/.installed${EXTRAS:+-$EXTRAS}"
if [ ! -x .venv/bin/python ]; then
    echo "[wristjax] creating virtual environment in .venv" >&2
    "$PY" -m venv .venv
fi
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    echo "[wristjax] installing wristjax${EXTRAS:+[$EXTRAS]} and its dependencies (first run only, ~1 min)" >&2
    .venv/bin/python -m pip install -q --upgrade pip >&2
    .venv/bin/python -m pip install -q -e ".${EXTRAS:+[$EXTRAS]}" >&2
    touch "$stamp"
fi

#!/usr/bin/env bash
# Creates (once) the virtualenv holding the independent references podokin's
# tests compare against: OpenSim 4.6 (kinematics, dynamics) and statsmodels
# (mixed models). Prints the venv's python path on stdout; all else on stderr.
# The venv lives outside the clone so CI reuses it; PODOKIN_VENV overrides.
set -euo pipefail
venv="${PODOKIN_VENV:-${HOME:-/root}/.cache/podokin-venv}"
py="$venv/bin/python"
lock="${venv}.lock"
mkdir -p "$(dirname "$venv")"
exec 9>"$lock"
flock 9
if ! "$py" -c "import opensim, statsmodels, numpy" >/dev/null 2>&1; then
  echo "ensure_venv: creating $venv (opensim==4.6, statsmodels)" >&2
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install -q --disable-pip-version-check \
    "opensim==4.6" "statsmodels>=0.14" numpy pandas >&2
fi
echo "$py"

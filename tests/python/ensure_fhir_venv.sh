#!/usr/bin/env bash
# Creates (once) the virtualenv of the independent FHIR R4 validator:
# fhir.resources 6.1.0 (the last line that models FHIR R4, 4.0.1; its later
# versions are R4B and R5) on pydantic 1. Separate from the OpenSim venv
# (ensure_venv.sh) and the API-contract venv (ensure_api_venv.sh), so their
# pins never clash. Prints the venv's python path on stdout; all else on
# stderr. The venv lives outside the clone so CI reuses it;
# PODOKIN_FHIR_VENV overrides. A pin change (the stamp) rebuilds it.
set -euo pipefail
venv="${PODOKIN_FHIR_VENV:-${HOME:-/root}/.cache/podokin-venv-fhir}"
py="$venv/bin/python"
lock="${venv}.lock"
pins=(
  "fhir.resources==6.1.0"
  "pydantic==1.10.27"
)
stamp="$(printf '%s\n' "${pins[@]}" | sha256sum | cut -c1-16)"
mkdir -p "$(dirname "$venv")"
exec 9>"$lock"
flock 9
if [ "$(cat "$venv/.podokin-pins" 2>/dev/null)" != "$stamp" ] || ! "$py" -c "import fhir.resources.bundle" >/dev/null 2>&1; then
  echo "ensure_fhir_venv: creating $venv (${pins[*]})" >&2
  rm -rf "$venv"
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install -q --disable-pip-version-check "${pins[@]}" >&2
  echo "$stamp" >"$venv/.podokin-pins"
fi
echo "$py"

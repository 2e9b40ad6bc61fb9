#!/usr/bin/env bash
# Creates (once) the virtualenv holding the API-contract tools: an
# independent OpenAPI validator (openapi-spec-validator), schemathesis and
# the client generator openapi-python-client (plus what a generated client
# imports: httpx, attrs, python-dateutil). Pinned versions; separate from the
# OpenSim venv of ensure_venv.sh, which it never touches.
# Prints the venv's python path on stdout; all else on stderr.
# The venv lives outside the clone so CI reuses it; PODOKIN_API_VENV overrides.
set -euo pipefail
venv="${PODOKIN_API_VENV:-${HOME:-/root}/.cache/podokin-venv-api}"
py="$venv/bin/python"
lock="${venv}.lock"
# Bump this stamp when a pin changes: the venv is then rebuilt.
pins=(
  "openapi-spec-validator==0.7.2"
  "schemathesis==4.3.18"
  "openapi-python-client==0.26.2"
  "httpx>=0.28,<0.29"
  "attrs>=24"
  "python-dateutil>=2.8"
)
stamp="$(printf '%s\n' "${pins[@]}" | sha256sum | cut -c1-16)"
mkdir -p "$(dirname "$venv")"
exec 9>"$lock"
flock 9
if [ "$(cat "$venv/.podokin-pins" 2>/dev/null)" != "$stamp" ] || ! "$py" -c "import openapi_spec_validator, schemathesis, openapi_python_client, httpx, attrs, dateutil" >/dev/null 2>&1; then
  echo "ensure_api_venv: creating $venv (${pins[*]})" >&2
  rm -rf "$venv"
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install -q --disable-pip-version-check "${pins[@]}" >&2
  echo "$stamp" >"$venv/.podokin-pins"
fi
echo "$py"

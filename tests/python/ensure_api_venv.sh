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
pins=(
  "openapi-spec-validator==0.7.2"
  "schemathesis==4.3.18"
  "openapi-python-client==0.26.2"
  "httpx>=0.28,<0.29"
  "attrs>=24"
  "python-dateutil>=2.8"
)
exec bash "$(dirname "$0")/pinned_venv.sh" ensure_api_venv "$venv" "openapi_spec_validator, schemathesis, openapi_python_client, httpx, attrs, dateutil" "${pins[@]}"

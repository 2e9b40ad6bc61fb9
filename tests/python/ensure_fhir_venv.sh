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
pins=(
  "fhir.resources==6.1.0"
  "pydantic==1.10.27"
)
exec bash "$(dirname "$0")/pinned_venv.sh" ensure_fhir_venv "$venv" "fhir.resources.bundle" "${pins[@]}"

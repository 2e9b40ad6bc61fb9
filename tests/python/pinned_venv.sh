#!/usr/bin/env bash
# Creates (once) a virtualenv holding exactly the given pins, rebuilt when
# the pins change (a stamp of them is kept in the venv) or when IMPORTS no
# longer import. Shared by ensure_api_venv.sh and ensure_fhir_venv.sh.
# Usage: bash pinned_venv.sh LABEL VENV_DIR "IMPORTS" PIN [PIN ...]
#   IMPORTS: a comma-separated Python import list checked after creation.
# Prints the venv's python path on stdout; all else on stderr. A lock file
# next to the venv keeps parallel callers from building it twice.
set -euo pipefail
label="$1" venv="$2" imports="$3"
shift 3
pins=("$@")
py="$venv/bin/python"
stamp="$(printf '%s\n' "${pins[@]}" | sha256sum | cut -c1-16)"
mkdir -p "$(dirname "$venv")"
exec 9>"${venv}.lock"
flock 9
if [ "$(cat "$venv/.podokin-pins" 2>/dev/null)" != "$stamp" ] || ! "$py" -c "import $imports" >/dev/null 2>&1; then
  echo "$label: creating $venv (${pins[*]})" >&2
  rm -rf "$venv"
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install -q --disable-pip-version-check "${pins[@]}" >&2
  echo "$stamp" >"$venv/.podokin-pins"
fi
echo "$py"

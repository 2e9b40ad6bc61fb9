#!/usr/bin/env bash
# The API contract as a client sees it, on SQLite and on Postgres:
#  1. the served /openapi.json equals the committed openapi/openapi.json and
#     is valid OpenAPI 3.1 for openapi-spec-validator (0 errors);
#  2. openapi-python-client generates a client from the served document
#     (at test time, into a temp dir; nothing of it is committed or edited);
#  3. tests/python/client_workflow.py runs a clinic's workflow through that
#     client against `podokin serve` with its in-process workers, and
#     tests/python/keepalive_check.py checks that uploads answered before
#     their body is read leave the connection usable.
# Builds the release binary unless PODOKIN_BIN is set; Postgres at
# PODOKIN_TEST_POSTGRES (default postgres://postgres@127.0.0.1:5432/test),
# where each run creates and drops a database of its own.
# Usage: bash tests/python/api_client.sh   (PODOKIN_API_BACKENDS="sqlite postgres")
# Venv: tests/python/ensure_api_venv.sh (~/.cache/podokin-venv-api).
set -euo pipefail
cd "$(dirname "$0")/../.."

py="$(bash tests/python/ensure_api_venv.sh)"
venv="$(dirname "$(dirname "$py")")"
pg_admin="${PODOKIN_TEST_POSTGRES:-postgres://postgres@127.0.0.1:5432/test}"
backends="${PODOKIN_API_BACKENDS:-sqlite postgres}"

if [ -n "${PODOKIN_BIN:-}" ]; then
  bin="$PODOKIN_BIN"
else
  cargo build --release --locked --quiet --bin podokin >&2
  target_dir="$(cargo metadata --format-version 1 --no-deps | "$py" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')"
  bin="$target_dir/release/podokin"
fi

tmp="$(mktemp -d "${TMPDIR:-/tmp}/podokin-api-client.XXXXXX")"
server_pid=""
pg_db=""
cleanup() {
  if [ -n "$server_pid" ]; then kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; server_pid=""; fi
  if [ -n "$pg_db" ]; then psql -q "$pg_admin" -c "DROP DATABASE IF EXISTS $pg_db WITH (FORCE)" >/dev/null 2>&1 || true; pg_db=""; fi
}
trap 'cleanup; if [ -n "${PODOKIN_API_KEEP:-}" ]; then echo "kept $tmp" >&2; else rm -rf "$tmp"; fi' EXIT

"$bin" synth --out "$tmp/synth" --seed 3 >/dev/null
passed=0
failed=0
for backend in $backends; do
  echo "--- api_client.sh: $backend"
  case "$backend" in
    sqlite) db="sqlite://$tmp/podokin.db" ;;
    postgres)
      pg_db="podokin_api_$("$py" -c 'import uuid; print(uuid.uuid4().hex)')"
      psql -q "$pg_admin" -c "CREATE DATABASE $pg_db" >/dev/null
      db="${pg_admin%/*}/$pg_db"
      ;;
    *) echo "api_client.sh: unknown backend $backend" >&2; exit 2 ;;
  esac
  port="$("$py" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
  base="http://127.0.0.1:$port"
  key="$("$bin" clinic create "Client workflow clinic" --database-url "$db" | tail -n 1)"
  RUST_LOG="${RUST_LOG:-warn}" "$bin" serve --database-url "$db" --bind "127.0.0.1:$port" --workers 2 --poll-ms 50 \
    >"$tmp/server-$backend.log" 2>&1 &
  server_pid=$!
  for _ in $(seq 1 100); do
    if "$py" -c "import urllib.request,sys; urllib.request.urlopen(sys.argv[1], timeout=1)" "$base/healthz" 2>/dev/null; then break; fi
    sleep 0.1
  done
  ok=1
  # 1. The served document: the committed one, and valid.
  "$py" -c "import urllib.request,sys; open(sys.argv[2],'wb').write(urllib.request.urlopen(sys.argv[1]).read())" "$base/openapi.json" "$tmp/served.json"
  if "$py" tests/python/check_openapi.py "$tmp/served.json" openapi/openapi.json; then :; else ok=0; fi
  # 2. A client generated from it (warnings fail the generation).
  gen="$tmp/gen-$backend"
  mkdir -p "$gen"
  if (cd "$gen" && PATH="$venv/bin:$PATH" "$venv/bin/openapi-python-client" generate --path "$tmp/served.json" \
        --meta none --output-path "$gen/podokin_client" --fail-on-warning >"$gen/generate.log" 2>&1); then
    echo "api_client.sh: generated $(find "$gen/podokin_client" -name '*.py' | wc -l) modules with $("$venv/bin/openapi-python-client" --version)"
    # 3. The workflow through it.
    if PYTHONPATH="$gen" "$py" tests/python/client_workflow.py "$base" "$key" "$tmp/synth"; then :; else ok=0; fi
    if "$py" tests/python/keepalive_check.py "$base" "$key" "$tmp/synth"; then :; else ok=0; fi
  else
    cat "$gen/generate.log"
    echo "api_client.sh: openapi-python-client refused the document"
    ok=0
  fi
  if grep -q panicked "$tmp/server-$backend.log"; then echo "api_client.sh: the server panicked"; grep -A5 panicked "$tmp/server-$backend.log"; ok=0; fi
  if [ "$ok" = 1 ]; then passed=$((passed + 1)); else failed=$((failed + 1)); tail -20 "$tmp/server-$backend.log"; fi
  cleanup
done
echo "api_client: $passed passed, $failed failed"
[ "$failed" -eq 0 ]

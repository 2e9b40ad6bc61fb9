#!/usr/bin/env bash
# Schemathesis against podokin's own /openapi.json, gating: generated (valid
# and invalid) calls to every operation with a real admin key, against seeded
# data, checking that no answer is a server error and that every answer
# conforms to the document (status codes, content types, headers, response
# schemas).
#
# Starts `podokin serve` (release build, built here unless PODOKIN_BIN is
# set) on a temp SQLite database and a free loopback port with one worker,
# seeds it (tests/python/api_seed.py: two patients, a trial with pressure and
# markers, its ingest and estimate jobs, a one-insole prediction, an uploader
# key), then restarts it without workers (so the predictions and
# recommendations schemathesis queues wait instead of taking the CPU) and runs
# schemathesis with every operation's path `id` pinned to a real one
# (DELETE /v1/patients/{id} and DELETE /v1/keys/{id} get a patient and a key
# of their own). Bounded by SCHEMATHESIS_MAX_EXAMPLES per operation (default
# 100) and a wall clock of SCHEMATHESIS_TIMEOUT seconds (default 600).
#
# Passes (exit 0) when schemathesis reports no failed check, no answer is a
# 5xx, the server log has no panic, every 4xx is a problem body, and fewer
# than half of the calls were answered 404.
# Usage: bash tests/python/schemathesis.sh [more schemathesis run options]
# Venv: tests/python/ensure_api_venv.sh (~/.cache/podokin-venv-api).
set -euo pipefail
cd "$(dirname "$0")/../.."

max_examples="${SCHEMATHESIS_MAX_EXAMPLES:-100}"
wall="${SCHEMATHESIS_TIMEOUT:-600}"
seed="${SCHEMATHESIS_SEED:-9}"
py="$(bash tests/python/ensure_api_venv.sh)"
venv="$(dirname "$(dirname "$py")")"
st="$venv/bin/schemathesis"
echo "schemathesis.sh: $("$st" --version)" >&2

if [ -n "${PODOKIN_BIN:-}" ]; then
  bin="$PODOKIN_BIN"
else
  cargo build --release --locked --quiet --bin podokin >&2
  target_dir="$(cargo metadata --format-version 1 --no-deps | "$py" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')"
  bin="$target_dir/release/podokin"
fi

tmp="$(mktemp -d "${TMPDIR:-/tmp}/podokin-schemathesis.XXXXXX")"
server_pid=""
stop_server() {
  if [ -n "$server_pid" ]; then kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; server_pid=""; fi
}
cleanup() {
  stop_server
  if [ -n "${SCHEMATHESIS_KEEP:-}" ]; then echo "kept $tmp" >&2; else rm -rf "$tmp"; fi
}
trap cleanup EXIT

db="sqlite://$tmp/podokin.db"
port="$("$py" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
base="http://127.0.0.1:$port"
start_server() {
  RUST_LOG="${RUST_LOG:-warn}" "$bin" serve --database-url "$db" --bind "127.0.0.1:$port" --workers "$1" --poll-ms 50 \
    >>"$tmp/server.log" 2>&1 &
  server_pid=$!
  for _ in $(seq 1 100); do
    if "$py" -c "import urllib.request,sys; urllib.request.urlopen(sys.argv[1], timeout=1)" "$base/healthz" 2>/dev/null; then return 0; fi
    sleep 0.1
  done
  echo "schemathesis.sh: the server did not start" >&2; cat "$tmp/server.log" >&2; exit 1
}
key="$("$bin" clinic create "Schemathesis clinic" --database-url "$db" | tail -n 1)"
"$bin" synth --out "$tmp/synth" --seed 3 >/dev/null
start_server 1
# Header values: HTTP forbids control characters in them (RFC 9110 5.5), and
# the server's HTTP layer answers such a request with a bare 400 before any
# handler sees it; schemathesis would generate them (all of 0-255 but CR, LF).
ctl="$("$py" -c 'print("".join("\\u%04x" % c for c in [*range(0, 9), *range(10, 32), 127]))')"
printf '[generation]\nallow-x00 = false\nexclude-header-characters = "%s"\n\n' "$ctl" >"$tmp/schemathesis.toml"
"$py" tests/python/api_seed.py "$base" "$key" "$tmp/synth" "$tmp/schemathesis.toml"
stop_server
start_server 0

checks="not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,response_schema_conformance"
set +e
# From the temp dir: schemathesis writes a .schemathesis/ cache in its cwd.
hooks_dir="$(pwd)/tests/python"
(cd "$tmp" && PYTHONPATH="$hooks_dir" SCHEMATHESIS_HOOKS=schemathesis_hooks timeout --signal=INT --kill-after=20 "$wall" "$st" --config-file "$tmp/schemathesis.toml" run "$base/openapi.json" \
  --checks "$checks" \
  --continue-on-failure \
  --max-examples "$max_examples" \
  --seed "$seed" \
  --workers 1 \
  --phases examples,coverage,fuzzing \
  --generation-database none \
  --suppress-health-check all \
  --request-timeout 30 \
  -H "Authorization: Bearer $key" \
  --report har --report-har-path "$tmp/main.har" \
  --no-color "$@" >"$tmp/main.out" 2>&1)
rc=$?
set -e
echo "--- schemathesis"
# Schemathesis's own summary: phases, failures by check, test cases.
sed -n '/^=* SUMMARY =*$/,$p' "$tmp/main.out" | grep -v '^ *- HAR:' | sed '/^Reports:$/d'
if [ "${SCHEMATHESIS_VERBOSE:-}" = 1 ] || [ "$rc" -ne 0 ]; then
  echo "--- failures"
  sed -n '/^=* FAILURES =*$/,/^=* SUMMARY =*$/p' "$tmp/main.out" | head -300
fi
if [ "$rc" -eq 124 ] || [ "$rc" -eq 130 ]; then echo "schemathesis.sh: wall clock of ${wall}s reached (run cut short)"; fi
echo
set +e
"$py" - "$tmp/server.log" "$tmp/main.har" "$rc" <<'PY'
import collections, json, sys
log, har, rc = sys.argv[1], sys.argv[2], int(sys.argv[3])
try:
    entries = json.load(open(har))["log"]["entries"]
except Exception as e:
    print(f"schemathesis.sh: no HAR report {har} ({e})")
    sys.exit(2)
hist = collections.Counter(e["response"]["status"] for e in entries)
not_problem = 0
for e in entries:
    s = e["response"]["status"]
    ct = next((h["value"] for h in e["response"]["headers"] if h["name"].lower() == "content-type"), "")
    if s >= 400 and not ct.startswith("application/problem+json"):
        not_problem += 1
server_errors = sum(n for s, n in hist.items() if s >= 500 or s == 0)
panics = sum(1 for line in open(log, errors="replace") if "panicked" in line)
share_404 = hist.get(404, 0) / max(len(entries), 1)
print(f"schemathesis calls: {len(entries)}")
print("status histogram: " + ", ".join(f"{s}: {n}" for s, n in sorted(hist.items())))
print(f"answered 404: {hist.get(404, 0)} ({100 * share_404:.1f} %; must be < 50 %)")
print(f"server errors (5xx or no response): {server_errors}")
print(f"4xx answers without an application/problem+json body: {not_problem}")
print(f"panics in the server log: {panics}")
print(f"schemathesis exit status: {rc} (non-zero when a check failed)")
bad = [rc != 0, server_errors > 0, panics > 0, not_problem > 0, share_404 >= 0.5, len(entries) == 0]
print("schemathesis gate: " + ("passed" if not any(bad) else "FAILED"))
sys.exit(1 if any(bad) else 0)
PY
gate=$?
set -e
exit "$gate"

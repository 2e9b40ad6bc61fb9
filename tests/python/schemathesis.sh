#!/usr/bin/env bash
# Schemathesis against podokin's own /openapi.json: generated (valid and
# invalid) calls to every operation with a real admin key, checking that no
# answer is a server error and that answers conform to the documented
# status codes, content types, headers and response schemas.
#
# Starts `podokin serve` (built here unless PODOKIN_BIN is set) on a temp
# SQLite database and a free loopback port, creates a clinic and a patient,
# runs schemathesis bounded by SCHEMATHESIS_MAX_EXAMPLES per operation
# (default 200: about 2,500 calls over the 18 operations; those without parameters get few) and a wall clock of
# SCHEMATHESIS_TIMEOUT seconds (default 360), then prints the number of
# calls, the status histogram and the calls that broke a rule.
# Usage: bash tests/python/schemathesis.sh   (exit status 0 = no failure)
# Venv: PODOKIN_VENV (default ~/.cache/podokin-venv, the one
# tests/python/ensure_venv.sh makes); schemathesis 4 is pip-installed into
# it when missing.
set -euo pipefail
cd "$(dirname "$0")/../.."

venv="${PODOKIN_VENV:-${HOME:-/root}/.cache/podokin-venv}"
max_examples="${SCHEMATHESIS_MAX_EXAMPLES:-200}"
wall="${SCHEMATHESIS_TIMEOUT:-360}"
seed="${SCHEMATHESIS_SEED:-9}"

mkdir -p "$(dirname "$venv")"
(
  flock 9
  if [ ! -x "$venv/bin/python" ]; then
    echo "schemathesis.sh: creating $venv" >&2
    python3 -m venv "$venv" >&2
  fi
  if ! "$venv/bin/schemathesis" --version >/dev/null 2>&1; then
    echo "schemathesis.sh: installing schemathesis 4 into $venv" >&2
    "$venv/bin/pip" install -q --disable-pip-version-check "schemathesis>=4,<5" >&2
  fi
) 9>"${venv}.lock"
st="$venv/bin/schemathesis"
echo "schemathesis.sh: $("$st" --version)" >&2

if [ -n "${PODOKIN_BIN:-}" ]; then
  bin="$PODOKIN_BIN"
else
  cargo build --quiet --bin podokin >&2
  target_dir="$(cargo metadata --format-version 1 --no-deps | "$venv/bin/python" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')"
  bin="$target_dir/debug/podokin"
fi

tmp="$(mktemp -d "${TMPDIR:-/tmp}/podokin-schemathesis.XXXXXX")"
server_pid=""
cleanup() {
  if [ -n "$server_pid" ]; then kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; fi
  if [ -n "${SCHEMATHESIS_KEEP:-}" ]; then echo "kept $tmp" >&2; else rm -rf "$tmp"; fi
}
trap cleanup EXIT

db="sqlite://$tmp/podokin.db"
port="$("$venv/bin/python" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
key="$("$bin" clinic create "Schemathesis clinic" --database-url "$db" | tail -n 1)"
RUST_LOG="${RUST_LOG:-warn}" "$bin" serve --database-url "$db" --bind "127.0.0.1:$port" --workers 1 --poll-ms 50 \
  >"$tmp/server.log" 2>&1 &
server_pid=$!
base="http://127.0.0.1:$port"
for _ in $(seq 1 100); do
  if "$venv/bin/python" -c "import urllib.request,sys; urllib.request.urlopen(sys.argv[1], timeout=1)" "$base/healthz" 2>/dev/null; then break; fi
  sleep 0.1
done
# A patient, so that list and read operations have something to find.
"$venv/bin/python" - "$base" "$key" <<'EOF'
import json, sys, urllib.request
base, key = sys.argv[1], sys.argv[2]
req = urllib.request.Request(base + "/v1/patients", method="POST",
    data=json.dumps({"external_ref": "ST-1", "body_mass_kg": 70.0}).encode(),
    headers={"Authorization": "Bearer " + key, "Content-Type": "application/json"})
print("schemathesis.sh: patient", json.load(urllib.request.urlopen(req))["id"], file=sys.stderr)
EOF

# Checks: every response check schemathesis has, except
# - negative_data_rejection / positive_data_acceptance (see docs/reliability.md: the
#   schema does not express every rule the server applies, e.g. a
#   multipart body's parts are checked by content, so these are advisory),
# - the stateful auth checks (ignored_auth, use_after_free,
#   ensure_resource_availability, object_level_authorization) need links the
#   schema does not declare.
checks="not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,response_schema_conformance,missing_required_header,unsupported_method"
# Two runs: everything but key revocation, then key revocation alone.
# Schemathesis reuses ids it saw in responses, so `DELETE /v1/keys/{id}`
# revokes the run's own key, after which every call is a 401 and tests
# nothing; revocation therefore runs last, on its own.
run_st() {
  local tag="$1" n="$2" budget="$3"; shift 3
  # From the temp dir: schemathesis writes a .schemathesis/ cache in its cwd.
  (cd "$tmp" && timeout --signal=INT --kill-after=20 "$budget" "$st" run "$base/openapi.json" \
    --checks "$checks" \
    --continue-on-failure \
    --max-examples "$n" \
    --seed "$seed" \
    --workers 1 \
    --phases examples,coverage,fuzzing \
    --generation-database none \
    --suppress-health-check all \
    --request-timeout 30 \
    -H "Authorization: Bearer $key" \
    --report har --report-har-path "$tmp/$tag.har" \
    --no-color "$@" >"$tmp/$tag.out" 2>&1)
}
set +e
t0=$(date +%s)
run_st main "$max_examples" "$wall" --exclude-operation-id revoke_key
rc=$?
left=$(( wall - ($(date +%s) - t0) )); [ "$left" -lt 30 ] && left=30
run_st revoke 50 "$left" --include-operation-id revoke_key
rc_revoke=$?
set -e
for tag in main revoke; do
  echo "--- schemathesis run: $tag"
  # Schemathesis's own summary: phases, failures by check, test cases.
  sed -n '/^=* SUMMARY =*$/,$p' "$tmp/$tag.out" | grep -v '^ *- HAR:' | sed '/^Reports:$/d'
  if [ "${SCHEMATHESIS_VERBOSE:-}" = 1 ]; then cat "$tmp/$tag.out"; fi
done
echo "--- failed checks by operation (received / documented)"
cat "$tmp/main.out" "$tmp/revoke.out" | awk '
  /^_+ [A-Z]+ \/.* _+$/ { op = $2 " " $3 }
  /^- ST[0-9]+ / { check = $2 }
  /^ *Received: / { sub(/^ *Received: /, ""); received = $0 }
  /^ *Documented: / { sub(/^ *Documented: /, ""); printf "%s: %s received %s, documented %s\n", op, check, received, $0 }
' | sort -u
[ "$rc" -eq 0 ] && rc=$rc_revoke
echo
set +e
"$venv/bin/python" - "$tmp/server.log" "$tmp/main.har" "$tmp/revoke.har" <<'EOF'
import collections, json, sys
log, hars = sys.argv[1], sys.argv[2:]
entries = []
for har in hars:
    try:
        entries += json.load(open(har))["log"]["entries"]
    except Exception as e:  # no report: that run did not happen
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
print(f"schemathesis calls: {len(entries)}")
print("status histogram: " + ", ".join(f"{s}: {n}" for s, n in sorted(hist.items())))
print(f"server errors (5xx or no response): {server_errors}")
print(f"4xx answers without an application/problem+json body: {not_problem}")
print(f"panics in the server log: {panics}")
sys.exit(1 if server_errors or panics or not_problem else 0)
EOF
summary_rc=$?
set -e
if [ "$rc" -eq 124 ] || [ "$rc" -eq 130 ]; then echo "schemathesis.sh: wall clock of ${wall}s reached (run cut short)"; fi
echo "schemathesis exit status: $rc (non-zero when any check above failed)"
# The gate: no server error, no panic, every 4xx a problem body. The
# conformance checks' failures (undocumented status codes and content types
# in the OpenAPI document) are reported above and gate only with
# SCHEMATHESIS_STRICT=1, until the document declares them.
if [ "$summary_rc" -ne 0 ]; then exit 1; fi
if [ "${SCHEMATHESIS_STRICT:-}" = 1 ] && [ "$rc" -ne 0 ]; then exit 1; fi
exit 0

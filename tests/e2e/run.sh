#!/usr/bin/env bash
# End-to-end tests of the clinician pages: build the server, start it on a
# fresh SQLite database with in-process workers, run the headless-Chromium
# tests (tests/e2e/pages.test.mjs), stop the server. Exits non-zero on any
# failure. Screenshots go to tests/artifacts/ (gitignored).
#
# Needs: cargo, node >= 18 with npm, Debian's chromium and poppler-utils
# (installed with apt-get when missing and we are root).
# Env: CARGO_TARGET_DIR (cargo's), PODOKIN_E2E_PORT (default: a free port),
# CHROMIUM (default /usr/bin/chromium).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
cd "$repo"

log() { echo "[e2e] $*"; }

# 1. Chromium.
chromium_bin="${CHROMIUM:-/usr/bin/chromium}"
if [ ! -x "$chromium_bin" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    log "installing chromium with apt-get"
    timeout 600 apt-get update -qq
    DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y -qq chromium >/dev/null
  else
    echo "[e2e] $chromium_bin is missing; install Debian's chromium package" >&2
    exit 1
  fi
fi
export CHROMIUM="$chromium_bin"

# 1b. pdftotext and pdfinfo (poppler-utils) read the printed report back.
if ! command -v pdftotext >/dev/null || ! command -v pdfinfo >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    log "installing poppler-utils with apt-get"
    DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y -qq poppler-utils >/dev/null || { timeout 600 apt-get update -qq; DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y -qq poppler-utils >/dev/null; }
  else
    echo "[e2e] pdftotext is missing; install Debian's poppler-utils package" >&2
    exit 1
  fi
fi

# 2. playwright-core (exact version from package-lock.json).
if [ ! -d "$here/node_modules/playwright-core" ]; then
  log "installing playwright-core"
  (cd "$here" && timeout 300 npm install --no-audit --no-fund)
fi

# 3. The server binary, optimised: a stance simulation of the insole
# prediction takes ~4 s optimised but ~10 min in a debug build, and the
# estimate is several times faster too. (CI's scripts/test-all.sh has built
# the release dependencies with `cargo test --release` before this runs.)
log "building podokin (release)"
timeout 1800 cargo build --quiet --release --bin podokin
target_dir="${CARGO_TARGET_DIR:-$repo/target}"
bin="$target_dir/release/podokin"
[ -x "$bin" ] || { echo "[e2e] no binary at $bin" >&2; exit 1; }

# 4. A fresh database, a clinic and its key (the last line printed).
work="$(mktemp -d "${TMPDIR:-/tmp}/podokin-e2e.XXXXXX")"
server_pid=""
cleanup() {
  if [ -n "$server_pid" ] && kill -0 "$server_pid" 2>/dev/null; then
    kill "$server_pid" 2>/dev/null || true
    for _ in $(seq 1 50); do kill -0 "$server_pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$server_pid" 2>/dev/null || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT
export DATABASE_URL="sqlite://$work/e2e.db"
key="$(timeout 60 "$bin" clinic create "E2E clinic" | tail -n 1)"
[ -n "$key" ] || { echo "[e2e] no key from 'podokin clinic create'" >&2; exit 1; }

# 4b. Two synthetic trials (one subject, right foot) with pressure, markers
# and GRF for the upload-and-estimate and insole-prediction tests. Markers at
# the default 200 Hz: the barefoot simulation of the second trial estimated
# from 100 Hz markers fails the integrator's step floor (docs/pages.md).
timeout 120 "$bin" synth --out "$work/synth" --seed 11 --trials 2 --side R --foot normal >/dev/null

# 5. The server, on a free port, serving static/ from this checkout.
port="${PODOKIN_E2E_PORT:-$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1]); s.close()' 2>/dev/null || echo 18480)}"
export PODOKIN_STATIC_DIR="$repo/static"
"$bin" serve --bind "127.0.0.1:$port" --workers 2 --poll-ms 100 --heartbeat-seconds 1 --lease-seconds 10 >"$work/server.log" 2>&1 &
server_pid=$!
base="http://127.0.0.1:$port"
for i in $(seq 1 100); do
  if curl -fsS "$base/readyz" >/dev/null 2>&1; then break; fi
  if ! kill -0 "$server_pid" 2>/dev/null; then echo "[e2e] server exited:" >&2; cat "$work/server.log" >&2; exit 1; fi
  [ "$i" = 100 ] && { echo "[e2e] server not ready after 10 s" >&2; cat "$work/server.log" >&2; exit 1; }
  sleep 0.1
done
log "server at $base"

# 6. The tests (bounded).
status=0
PODOKIN_BASE="$base" PODOKIN_KEY="$key" PODOKIN_ARTIFACTS="$repo/tests/artifacts" \
  PODOKIN_SHARED_DATA="${PODOKIN_SHARED_DATA:-$repo/tests/data}" PODOKIN_SYNTH="$work/synth" \
  timeout 600 node "$here/pages.test.mjs" || status=$?
if [ "$status" != 0 ]; then
  echo "[e2e] FAILED (status $status); server log tail:" >&2
  tail -n 40 "$work/server.log" >&2
fi
exit "$status"

#!/usr/bin/env bash
# Runs every test of podokin: Rust unit and integration tests (SQLite and
# Postgres), the OpenSim and statsmodels comparisons (through a virtualenv
# this script's helpers create), and the bounded fuzz runs.
# Usage: bash scripts/test-all.sh   (from a fresh clone; nothing else to set up)
set -euo pipefail
cd "$(dirname "$0")/.."

# The Postgres server this machine runs at 127.0.0.1:5432 (trust auth,
# database `test`); start it if it is down.
if ! pg_isready -h 127.0.0.1 -p 5432 -q 2>/dev/null; then
  echo "test-all: starting PostgreSQL" >&2
  pg_ctlcluster --skip-systemctl-redirect "$(ls /etc/postgresql | head -1)" main start || true
  for _ in $(seq 1 30); do pg_isready -h 127.0.0.1 -p 5432 -q && break; sleep 1; done
fi
pg_isready -h 127.0.0.1 -p 5432 || { echo "test-all: PostgreSQL is not answering" >&2; exit 1; }
export PODOKIN_TEST_POSTGRES="${PODOKIN_TEST_POSTGRES:-postgres://postgres@127.0.0.1:5432/test}"

# Build cache outside the clone, reused between runs; a fresh one works too.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${HOME:-/root}/.cache/podokin-target}"

# The Python references (OpenSim 4.6, statsmodels) in their own venv.
PODOKIN_PYTHON="$(bash tests/python/ensure_venv.sh)"
export PODOKIN_PYTHON

# Fuzz and property tests stay bounded in CI.
export PODOKIN_FUZZ_CASES="${PODOKIN_FUZZ_CASES:-2000}"
export PROPTEST_CASES="${PROPTEST_CASES:-256}"
# A fixed seed makes CI's property tests reproducible (failures are kept in
# tests/*.proptest-regressions and re-checked first).
export PROPTEST_RNG_SEED="${PROPTEST_RNG_SEED:-20261213}"

# No function in src/ over 150 lines (issue 18); the script lists the longest.
python3 scripts/long-functions.py --max 150 --top 5

cargo test --locked --no-fail-fast -- --test-threads 2

# The insole simulations and the 20-trial estimate over HTTP take seconds
# optimised but minutes in a debug build: their tests are ignored in debug
# and run here, optimised.
cargo test --release --locked --no-fail-fast --test insoles_predict --test insoles_cli --test api_predict --test api_recommendation --test api_estimate --test api_calibration --test api_fhir --test indep_family --test insoles_study --test insoles_opensim --test estimator_trial --test dynamics_opensim --test api_patient_model -- --test-threads 2
cargo test --release --locked --no-fail-fast --test faults -- worker_killed_mid_sweep worker_killed_mid_study --test-threads 1

# The independent trial generator's own self-check (conventions between its
# files and the model: OpenSim IK and podokin MO recover ideal markers).
indep_out="$(mktemp -d)"
"$CARGO_TARGET_DIR/release/podokin" model export --out "$indep_out/foot.osim"
"$PODOKIN_PYTHON" tests/python/indep/check.py --model "$indep_out/foot.osim" --podokin "$CARGO_TARGET_DIR/release/podokin"
rm -rf "$indep_out"

# The API contract (issue 22), on the release binary the tests above built:
# the served /openapi.json equal to the committed one and valid OpenAPI 3.1
# (openapi-spec-validator), a client generated from it (openapi-python-client)
# running a clinic's workflow on SQLite and on Postgres, then schemathesis
# against seeded data, gating on its conformance checks. Their tools live in
# their own venv (tests/python/ensure_api_venv.sh, ~/.cache/podokin-venv-api).
bash tests/python/api_client.sh
bash tests/python/schemathesis.sh

# OpenSim must open what our TRC and .mot/.sto writers produce.
writer_out="$(mktemp -d)"
PODOKIN_WRITER_OUT="$writer_out" cargo test --locked --test formats_motion writers_emit -- --quiet
"$PODOKIN_PYTHON" tests/python/check_writers.py "$writer_out"/*.trc "$writer_out"/*.mot "$writer_out"/*.sto
rm -rf "$writer_out"

# The clinician pages, end to end in headless Chromium (installs Debian's
# chromium and playwright-core from npm on first use).
bash tests/e2e/run.sh

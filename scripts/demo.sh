#!/usr/bin/env bash
# make demo: migrate, create the demo login, generate and import the synthetic cohort, process it
# with a real Celery worker on the embedded (filesystem) broker, fit the machine from the cohort's
# instrumented trials and process them again with it, then serve on 127.0.0.1:8000.
set -euo pipefail
cd "$(dirname "$0")/.."
export DEBUG=1 ACLPRESS_VAR_DIR="${ACLPRESS_VAR_DIR:-$PWD/var/demo}"
BIN=.venv/bin
USER_NAME=demo
PASSWORD=demo-leg-press

rm -rf "$ACLPRESS_VAR_DIR"
$BIN/python manage.py migrate --verbosity 0
$BIN/python manage.py add_clinic_user "Demo clinic" "$USER_NAME" --password "$PASSWORD" --admin
$BIN/python -m estimation synth "$ACLPRESS_VAR_DIR/cohort" --seed 8 --demo --camera-hz 30
$BIN/python manage.py import_cohort "Demo clinic" "$ACLPRESS_VAR_DIR/cohort"

# -B: the embedded beat runs the sweeper, which recovers trials a killed worker or a lost message left.
$BIN/celery -A aclpress_web worker -B --schedule "$ACLPRESS_VAR_DIR/celerybeat-schedule" --loglevel warning \
  --concurrency 2 > "$ACLPRESS_VAR_DIR/worker.log" 2>&1 &
WORKER=$!
trap 'kill $WORKER 2>/dev/null || true' EXIT
$BIN/python manage.py wait_for_trials --timeout 600
# The demo clinic's machine fitted from the cohort's instrumented trials, leave-one-patient-out, and
# the trials estimated again with it: the calibrated peak and its 95 % interval, as a clinic with a
# force plate would see them.
$BIN/python manage.py fit_machines "Demo clinic" "$USER_NAME"
$BIN/python manage.py wait_for_trials --timeout 600

# DEMO_SERVE=0: load and process only (make screenshots uses the processed demo).
[ "${DEMO_SERVE:-1}" = 1 ] || exit 0
echo
echo "AclPress demo: http://127.0.0.1:8000   login: $USER_NAME / $PASSWORD"
echo "API: http://127.0.0.1:8000/api/v1/   docs: http://127.0.0.1:8000/api/docs/   admin: http://127.0.0.1:8000/admin/"
echo
$BIN/python manage.py runserver 127.0.0.1:8000 --noreload

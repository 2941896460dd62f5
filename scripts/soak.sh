#!/usr/bin/env bash
# The soak test under kill -9: see scripts/soak.py for what it runs and reports.
#   scripts/soak.sh [--minutes N] [--nodes N] [--kill-every S] [--seed S] [--out FILE] [--keep]
set -euo pipefail
cd "$(dirname "$0")/.."
exec python3 scripts/soak.py "$@"

#!/bin/bash
# Disable one self-check and run tests: ./tests/tools/drop_check.sh MODULE REGEX TEST_FILES...
# (see tests/tools/dropcheck.py); prints the pytest summary line, which must show a failure.
cd "$(dirname "$0")/../.."
mod=$1; rx=$2; shift 2
out=$(DROP_CHECK="$mod:$rx" PYTHONPATH=tests/tools python -m pytest -q -p no:cacheprovider -p dropcheck "$@" 2>&1 | tail -1)
echo "$mod:$rx -> $out"

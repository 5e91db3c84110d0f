#!/bin/sh
# Build the C host, unzip an FMU (default build/fmus/AbsRig.fmu) and run the host on it with a clean
# environment: PATH=/usr/bin:/bin and nothing else (ABS_COSIM_PYTHON is passed on if set). The FMU's
# loader finds a Python with numpy by itself (hosts/README.md). Everything goes to a temporary folder.
#
#   hosts/c/run_absrig.sh [host options]        e.g.  hosts/c/run_absrig.sh --set v0=15 > run.csv
#   FMU=build/fmus/PidController.fmu hosts/c/run_absrig.sh --inputs in.csv --outputs brake_torque
#
# PYTHON (default .venv/bin/python) is only used here, to find fmpy's FMI 2.0 headers and to unzip.
set -eu
PYTHON=${PYTHON:-.venv/bin/python}
FMU=${FMU:-build/fmus/AbsRig.fmu}
HERE=$(cd "$(dirname "$0")" && pwd)
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT INT TERM

HEADERS=$("$PYTHON" -c "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))")
gcc -O2 -std=c11 -D_DEFAULT_SOURCE -Wall -Wextra -Werror -I"$HEADERS" -o "$TMP/fmu_host" "$HERE/fmu_host.c" -ldl -lm
"$PYTHON" -m zipfile -e "$FMU" "$TMP/fmu"

status=0
if [ -n "${ABS_COSIM_PYTHON:-}" ]; then
    env -i PATH=/usr/bin:/bin ABS_COSIM_PYTHON="$ABS_COSIM_PYTHON" "$TMP/fmu_host" "$TMP/fmu" "$@" || status=$?
else
    env -i PATH=/usr/bin:/bin "$TMP/fmu_host" "$TMP/fmu" "$@" || status=$?
fi
exit $status

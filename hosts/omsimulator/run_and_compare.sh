#!/usr/bin/env bash
# Load every packed system (.ssp), unchanged, in OMSimulator - its command line and its Python package -,
# record every error and warning line, and compare each result with our Gauss-Seidel master.
#
# usage: hosts/omsimulator/run_and_compare.sh OMSIMULATOR [WORKDIR]
#   OMSIMULATOR  the OMSimulator executable of an installed build (…/bin/OMSimulator; this script does not
#                build it); its Python package is looked for in …/lib/*/OMSimulator (or set OMS_PYDIR to the
#                folder that holds OMSimulator/ and libOMSimulator.so)
#   WORKDIR      where systems, logs and results go (default: a new temporary folder); kept afterwards
# environment:
#   PYTHON   the interpreter with the project installed (default: .venv/bin/python, else python3)
#   FMU_ENV  none (default): the caller's environment (the FMUs' loader finds a Python with numpy
#            itself); python: give the OMSimulator executable LD_PRELOAD/PYTHONHOME/PYTHONPATH of $PYTHON
#            (a pythonfmu binary needs them in a process without Python)
#   SSPS     a folder with the .ssp files to use instead of building them into WORKDIR
#   STOP     stop time [s] given to OMSimulator (default 10, the systems' own; its command line would use 1)
#   ONLY     system names to run (space-separated; default: every shipped system, cosim.registry.SHIPPED)
# Runs per system: A = command line, B = Python package, and C = Python package with
# run_ssp.py --string-workaround for a system whose SSVs bind an ssv:String (none of ours since every
# choice is an Integer). Exit code: the number of systems for which neither A nor B gives our
# Gauss-Seidel result (max |difference| <= 1e-12 over the common times).
set -uo pipefail

ROOT=$(cd "$(dirname "$0")/../.." && pwd)
OMS=${1:?usage: $0 OMSIMULATOR [WORKDIR]  (OMSIMULATOR: path of the OMSimulator executable)}
[ -x "$OMS" ] || { echo "error: OMSIMULATOR $OMS is not an executable file" >&2; exit 255; }
OMS=$(cd "$(dirname "$OMS")" && pwd)/$(basename "$OMS")
if [ -z "${OMS_PYDIR:-}" ]; then
  OMS_PYDIR=$(dirname "$(ls -d "$(dirname "$OMS")"/../lib/*/OMSimulator 2>/dev/null | head -n 1)" 2>/dev/null || true)
fi
WORK=${2:-$(mktemp -d -t abs-cosim-omsimulator.XXXXXX)}
mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)
if [ -z "${PYTHON:-}" ]; then
  if [ -x "$ROOT/.venv/bin/python" ]; then PYTHON=$ROOT/.venv/bin/python; else PYTHON=python3; fi
fi
FMU_ENV=${FMU_ENV:-none}
STOP=${STOP:-10}
TOL=1e-12
cd "$ROOT"
CALLER_PYTHONPATH=${PYTHONPATH-}
py() { PYTHONPATH="$ROOT${CALLER_PYTHONPATH:+:$CALLER_PYTHONPATH}" "$PYTHON" "$@"; }
compare() { py hosts/compare_csv.py "$@"; }
# shellcheck disable=SC2207
SYSTEMS=(${ONLY:-$(py -c "from cosim import registry; print(*registry.SHIPPED)")})

echo "OMSimulator: $("$OMS" --version 2>&1 | head -n 1)"
echo "Python package: ${OMS_PYDIR:-(not found: runs B and C skipped)}"
echo "work folder: $WORK"

if [ -n "${SSPS:-}" ]; then
  SSP_DIR=$(cd "$SSPS" && pwd)
else
  py -m cosim.cli build -o "$WORK/build" > "$WORK/build.log" || { echo "error: abs-cosim build failed" >&2; exit 255; }
  SSP_DIR=$WORK/build/ssp
fi

HOST_NAME=OMSimulator
# shellcheck source=../host_env.sh
. "$ROOT/hosts/host_env.sh"

# names OMSimulator gives the columns: command line <model>.<system>.<component>.<variable>,
# Python package <system>.<component>.<variable>
prefixes() {
  py - "$1" <<'EOF'
import sys, zipfile, xml.etree.ElementTree as ET
ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
root = ET.fromstring(zipfile.ZipFile(sys.argv[1]).read("SystemStructure.ssd"))
system = root.find("ssd:System", ns).get("name")
print(f"{root.get('name')}.{system}. {system}.")
EOF
}

# max |difference| against the reference, or "-" when there is no result
against() {   # RESULT PREFIX REFERENCE
  [ -s "$1" ] || { echo "-"; return; }
  compare compare "$3" "$1" --strip-prefix "$2" --common-times 2>/dev/null | awk '/^max/{print $2}' | grep . || echo "?"
}

# the log lines worth keeping: errors, warnings, and what follows a C++ abort
messages() { grep -E "^(error|warning):|terminate called|what\(\)|Error|Traceback" "$1" | sort | uniq -c | sed 's/^/      /'; }

mkdir -p "$WORK/ref" "$WORK/A" "$WORK/B" "$WORK/C"
failed=0
rows=()
for s in "${SYSTEMS[@]}"; do
  ssp=$SSP_DIR/$s.ssp
  [ -f "$ssp" ] || { echo "error: $ssp is missing" >&2; exit 255; }
  # the reference: our master on the same file (same FMUs, same parameter sets)
  py -m cosim.cli run "$ssp" --algorithm gauss-seidel -o "$WORK/ref/$s.csv" > "$WORK/ref/$s.txt"
  read -r PREFIX_A PREFIX_B < <(prefixes "$ssp")
  echo
  echo "## $s"
  # (its abort is reported by the exit code; the shell's own "Aborted" line is dropped)
  (cd "$WORK/A" && "${HOST_ENV[@]}" timeout 900 "$OMS" --stopTime="$STOP" --resultFile="$s.mat" "$ssp" > "$s.log" 2>&1) 2>/dev/null
  rcA=$?
  echo "   A command line:         exit $rcA"; messages "$WORK/A/$s.log"
  rcB=-; rcC=-
  if [ -n "${OMS_PYDIR:-}" ]; then
    runs=(B)
    py -c "import sys; sys.path.insert(0, 'hosts/omsimulator'); import run_ssp; sys.exit(not run_ssp.ssv_strings(sys.argv[1]))" "$ssp" && runs+=(C)
    for run in "${runs[@]}"; do
      extra=(); [ $run = C ] && extra=(--string-workaround)
      (cd "$WORK/$run" && PYTHONPATH="$OMS_PYDIR" LD_LIBRARY_PATH="$OMS_PYDIR${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" \
         timeout 900 "$PYTHON" "$ROOT/hosts/omsimulator/run_ssp.py" "$ssp" --stop-time "$STOP" -o "$s.mat" \
         "${extra[@]}" > "$s.log" 2>&1)
      rc=$?
      [ $run = B ] && rcB=$rc || rcC=$rc
      label=$([ $run = B ] && echo "B Python package:      " || echo "C Python + workaround: ")
      echo "   $label exit $rc"; messages "$WORK/$run/$s.log"
    done
  fi
  dA=$(against "$WORK/A/$s.mat" "$PREFIX_A" "$WORK/ref/$s.csv")
  dB=$(against "$WORK/B/$s.mat" "$PREFIX_B" "$WORK/ref/$s.csv")
  dC=$(against "$WORK/C/$s.mat" "$PREFIX_B" "$WORK/ref/$s.csv")
  rows+=("$(printf '%-28s %6s %10s %6s %10s %6s %10s' "$s" "$rcA" "$dA" "$rcB" "$dB" "$rcC" "$dC")")
  ok=0
  for d in "$dA" "$dB"; do
    awk -v d="$d" -v t="$TOL" 'BEGIN{exit !(d != "-" && d != "?" && d + 0 <= t + 0)}' && ok=1
  done
  [ $ok = 1 ] || failed=$((failed + 1))
done

echo
echo "max |OMSimulator - abs-cosim run --algorithm gauss-seidel| over the common times (- = no result)"
printf '%-28s %6s %10s %6s %10s %6s %10s\n' system "A exit" "A diff" "B exit" "B diff" "C exit" "C diff"
printf '%s\n' "${rows[@]}"
echo "systems without an exact result from the unchanged file (A or B): $failed"
exit $failed

#!/usr/bin/env bash
# Run the six FMUs in fmusim (the Modelica Reference-FMUs' FMI host) and compare every output with the
# same FMU driven from Python with the same inputs (hosts/compare_csv.py simulate: cosim.slave.FmuSlave).
#
# usage: hosts/fmusim/run_and_compare.sh FMUSIM [WORKDIR]
#   FMUSIM   an fmusim executable (fmusim v0.0.39 was measured; this script does not build it)
#   WORKDIR  where FMUs, inputs and results go (default: a new temporary folder); kept afterwards
# environment:
#   PYTHON   the interpreter with the project installed (default: .venv/bin/python, else python3)
#   FMU_ENV  none (default): run the host with the caller's environment (the FMUs' loader finds a
#            Python with numpy itself); python: give fmusim LD_PRELOAD/PYTHONHOME/PYTHONPATH of $PYTHON, which a
#            pythonfmu binary needs in a process without Python (FMUs with pythonfmu's own binary)
#   FMUS     a folder with the six .fmu files to use instead of building them into WORKDIR
# exit code: 0 when every FMU ran and equals the Python run to the 16 digits fmusim prints; 1 otherwise
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/../.." && pwd)
FMUSIM=${1:?usage: $0 FMUSIM [WORKDIR]  (FMUSIM: path of an fmusim executable)}
[ -x "$FMUSIM" ] || { echo "error: FMUSIM $FMUSIM is not an executable file" >&2; exit 2; }
FMUSIM=$(cd "$(dirname "$FMUSIM")" && pwd)/$(basename "$FMUSIM")
WORK=${2:-$(mktemp -d -t abs-cosim-fmusim.XXXXXX)}
mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)
if [ -z "${PYTHON:-}" ]; then
  if [ -x "$ROOT/.venv/bin/python" ]; then PYTHON=$ROOT/.venv/bin/python; else PYTHON=python3; fi
fi
FMU_ENV=${FMU_ENV:-none}
STEP=1e-3
cd "$ROOT"
CALLER_PYTHONPATH=${PYTHONPATH-}
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"     # for this script's own Python calls only
py() { "$PYTHON" "$@"; }
compare() { py hosts/compare_csv.py "$@"; }

echo "fmusim: $("$FMUSIM" --version 2>&1 | head -1)"
echo "work folder: $WORK"

# -- FMUs ------------------------------------------------------------------------------------------
if [ -n "${FMUS:-}" ]; then
  FMU_DIR=$(cd "$FMUS" && pwd)
else
  py -m cosim.cli build -o "$WORK/build" > "$WORK/build.log"
  FMU_DIR=$WORK/build/fmus
fi
for f in AbsRig SlipReference PidController GrayPidController SmcController GraySmcController; do
  [ -f "$FMU_DIR/$f.fmu" ] || { echo "error: $FMU_DIR/$f.fmu is missing" >&2; exit 2; }
done

# -- the environment of fmusim ---------------------------------------------------------------------
HOST_NAME=fmusim
# shellcheck source=../host_env.sh
. "$ROOT/hosts/host_env.sh"

# -- inputs: a constant brake torque for the plant, closed-loop signals for the others --------------
mkdir -p "$WORK/loop" "$WORK/inputs" "$WORK/fmusim" "$WORK/python"
printf 'time,brake_torque\n0,5\n3,5\n' > "$WORK/inputs/AbsRig.csv"
for s in pid-constant gpid-constant smc-constant gsmc-constant pid-velocity; do
  py -m cosim.cli run "$s" -o "$WORK/loop/$s.csv" > "$WORK/loop/$s.txt"
done
CTRL_MAP=(slip=plant.slip_measured slip_ref=reference.slip_ref omega1=plant.omega1_measured
          omega2=plant.omega2_measured vehicle_speed=plant.vehicle_speed)
declare -A LOOP=([PidController]=pid-constant [GrayPidController]=gpid-constant
                 [SmcController]=smc-constant [GraySmcController]=gsmc-constant)
for f in "${!LOOP[@]}"; do
  compare columns "$WORK/loop/${LOOP[$f]}.csv" "${CTRL_MAP[@]}" -o "$WORK/inputs/$f.csv"
done
compare columns "$WORK/loop/pid-velocity.csv" vehicle_speed=plant.vehicle_speed -o "$WORK/inputs/SlipReference.csv"

# -- run and compare -------------------------------------------------------------------------------
status=0
printf '\n%-18s %6s %7s %12s %14s\n' FMU rows stop "max |diff|" "at 16 digits"
for f in AbsRig PidController GrayPidController SmcController GraySmcController SlipReference; do
  input=$WORK/inputs/$f.csv
  stop=$(tail -n 1 "$input" | cut -d, -f1)
  start=(); pyset=()
  if [ "$f" = SlipReference ]; then start=(--start-value mode velocity); pyset=(--set mode=velocity); fi
  if ! "${HOST_ENV[@]}" "$FMUSIM" --interface-type cs --stop-time "$stop" --output-interval "$STEP" \
        "${start[@]}" --input-file "$input" --output-file "$WORK/fmusim/$f.csv" \
        --logging-on --log-level warning --log-file "$WORK/fmusim/$f.log" "$FMU_DIR/$f.fmu"; then
    echo "$f: fmusim failed (log: $WORK/fmusim/$f.log)"; status=1; continue
  fi
  if ! compare simulate "$FMU_DIR/$f.fmu" --input "$input" --stop-time "$stop" --step "$STEP" "${pyset[@]}" \
      -o "$WORK/python/$f.csv" > /dev/null; then
    echo "$f: the Python run failed"; status=1; continue
  fi
  raw=$(compare compare "$WORK/fmusim/$f.csv" "$WORK/python/$f.csv") || { echo "$f: $raw"; status=1; continue; }
  rows=$(sed -n 's/ rows compared//p' <<< "$raw")
  if rounded=$(compare compare --digits 16 --tolerance 0 "$WORK/fmusim/$f.csv" "$WORK/python/$f.csv"); then :; else status=1; fi
  printf '%-18s %6s %7.6g %12s %14s\n' "$f" "$rows" "$stop" "$(awk '/^max/{print $2}' <<< "$raw")" \
      "$(awk '/^max/{print $2}' <<< "$rounded")"
done
[ $status = 0 ] && echo "all equal to the 16 digits fmusim prints" || echo "DIFFERENCES (see above)"
exit $status

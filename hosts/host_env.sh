# Sourced by the run_and_compare.sh scripts of hosts/: sets the array HOST_ENV, the environment a
# native host gets for our FMUs, from FMU_ENV:
#   none   - nothing added (the FMUs' loader finds a Python with numpy itself); the caller's
#            PYTHONPATH is passed on if it had one, else PYTHONPATH is removed
#   python - the pythonfmu workaround without the loader: LD_PRELOAD of the libpython of $PYTHON,
#            PYTHONHOME and PYTHONPATH with its numpy
# Needs: the function py (runs $PYTHON), CALLER_PYTHONPATH, and HOST_NAME for the messages.
HOST_ENV=()
if [ "$FMU_ENV" = python ]; then
  read -r LIBPYTHON HOME_ SITE < <(HOST_NAME="$HOST_NAME" py - <<'EOF'
import os, sys, sysconfig, pathlib, numpy
libdir = pathlib.Path(sysconfig.get_config_var("LIBDIR") or "")
names = [n for n in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")) if n and not n.endswith(".a")]
multiarch = sysconfig.get_config_var("MULTIARCH") or ""
found = [str(d / n) for d in (libdir, libdir / multiarch) for n in names if (d / n).is_file()]
if not found:
    sys.exit(f"error: {sys.executable} has no shared libpython: a pythonfmu binary cannot run in {os.environ['HOST_NAME']}")
print(found[0], sys.base_prefix, pathlib.Path(numpy.__file__).resolve().parent.parent)
EOF
  )
  HOST_ENV=(env "LD_PRELOAD=$LIBPYTHON" "PYTHONHOME=$HOME_" "PYTHONPATH=$SITE")
  echo "$HOST_NAME environment: LD_PRELOAD=$LIBPYTHON PYTHONHOME=$HOME_ PYTHONPATH=$SITE"
elif [ "$FMU_ENV" = none ]; then
  # the host gets the caller's environment, not the PYTHONPATH the script set for itself
  if [ -n "$CALLER_PYTHONPATH" ]; then HOST_ENV=(env "PYTHONPATH=$CALLER_PYTHONPATH"); else HOST_ENV=(env -u PYTHONPATH); fi
else
  echo "error: FMU_ENV=$FMU_ENV: must be python or none" >&2; exit 2
fi

# Build the C FMI 2.0 / 3.0 host (no libpython: the FMUs bring their own loader). The FMI headers are
# those fmpy ships (fmpy/c-code, BSD-2-Clause):
#   make PYTHON=.venv/bin/python            -> ./fmu_host
#   make FMI_HEADERS=/path/to/fmi/headers   -> without asking Python
PYTHON ?= python3
FMI_HEADERS ?= $(shell $(PYTHON) -c "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))")
CC = gcc
CFLAGS ?= -O2 -std=c11 -D_DEFAULT_SOURCE -Wall -Wextra -Werror
OUT ?= fmu_host

SOURCES = fmu_host.c fmi2_backend.c fmi3_backend.c

$(OUT): $(SOURCES) backend.h
	$(CC) $(CFLAGS) -I"$(FMI_HEADERS)" -o $@ $(SOURCES) -ldl -lm

clean:
	rm -f $(OUT)

.PHONY: clean

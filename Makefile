# Every target creates and uses .venv itself, so a fresh clone needs nothing but Python 3.11+.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
HOST ?= 127.0.0.1
IMAGE ?= localhost/vecomp:dev
PORT ?= 8000

.PHONY: install run test lint typecheck bench bench-drilling demo openapi image container-smoke clean

$(STAMP): pyproject.toml setup.py solver/_chain.c solver/gcode/_text.c solver/lp/_basic.c solver/lp/_svd.c solver/lp/_bandqp.c solver/lp/_chains.c
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null
	$(PY) -m pip install -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/vecomp serve --host $(HOST) --port $(PORT)

test: $(STAMP)
	$(PY) -m ruff check solver service tests bench
	$(PY) -m mypy
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m ruff check solver service tests bench

typecheck: $(STAMP)
	$(PY) -m mypy

bench: $(STAMP)
	$(PY) -m bench.run $(BENCH_ARGS)

bench-drilling: $(STAMP)
	$(PY) -m bench.drilling $(BENCH_ARGS)

demo: $(STAMP)
	$(VENV)/bin/vecomp demo -o demo-output

openapi: $(STAMP)
	$(PY) -m service.export_openapi openapi/openapi.json

image:
	SMOKE_BUILD_ONLY=1 VECOMP_IMAGE=$(IMAGE) .ci/container-smoke.sh

container-smoke:
	.ci/container-smoke.sh

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache demo-output

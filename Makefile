# quatanim developer entry points. Everything installs into the project folder:
# Python packages into .venv/, npm tools (Khronos glTF-Validator, gltf-transform, gltfpack,
# meshoptimizer, three) into node_modules/. Nothing is installed system-wide.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PY := $(BIN)/python
STAMP_PY := $(VENV)/.installed
STAMP_NPM := node_modules/.installed
KERNELS := quatanim/.kernels-built

.PHONY: install demo test bench lint clean

install: $(STAMP_PY) $(STAMP_NPM) $(KERNELS)
	@# Bytecode for the package (an editable install writes none): start-up stays fast even
	@# where PYTHONDONTWRITEBYTECODE is set.
	@$(PY) -m compileall -q quatanim

$(STAMP_PY): pyproject.toml setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip "setuptools>=77"
	$(PY) -m pip install --quiet -e '.[test,plot]'
	touch $@

# The C kernels (pip's editable install builds them too; this rebuilds after an edit).
$(KERNELS): quatanim/_kernels.c setup.py $(STAMP_PY)
	$(PY) setup.py --quiet build_ext --inplace
	touch $@

$(STAMP_NPM): package.json package-lock.json
	npm ci --no-audit --no-fund --loglevel=error
	touch $@

demo: install
	$(MAKE) -C samples QUATANIM=$(abspath $(BIN))/quatanim

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) bench/bench_core.py
	$(PY) bench/bench_startup.py
	$(PY) bench/bench_resample.py
	$(PY) bench/bench_bytes.py
	$(PY) bench/bench_distance.py

lint: install
	$(BIN)/ruff check quatanim tests bench
	$(BIN)/mypy

clean:
	rm -rf $(VENV) node_modules samples/out tests/out bench/out

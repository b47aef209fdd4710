# Everything a fresh machine with only Python needs: `make reproduce` (the main job) and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install reproduce test bench clean test-cpu-paths

$(STAMP): pyproject.toml Makefile
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first and pinned: the CPU build (a bare `torch` would pull a multi-GB CUDA build)
	$(BIN)/python -m pip install -q torch==2.13.0
	# the dvc extra too: tests/test_dvc.py runs `dvc repro` for real (about 15 s more with pip's cache warm);
	# the vista extra too: tests/test_vista_real.py drives VISTA for real (also needs ffmpeg and Mesa EGL, see .ci/run)
	# setuptools' one "Editable installation" notice (cli/, stages/ and conf/ are mapped into synbench.* by package-dir,
	# so it installs a meta-path finder and says a folder named like the package could shadow it: here that folder is
	# the package) is information, not a fault; the filter hides that message only
	PYTHONWARNINGS='ignore:Editable installation' $(BIN)/python -m pip install -q -e '.[test,dvc,vista,export,ray]'
	touch $(STAMP)

install: $(STAMP)

reproduce: $(STAMP)
	$(BIN)/synbench reproduce experiment=default

# one pytest worker per core (pytest-xdist), a test file per worker: the suite is mostly single-threaded
# processes and small trainings (on a 2-core AVX2 EPYC: 12 min 51 s of wall time in a fresh clone, compiling numba's
# kernels first, with the schema's property tests, the crafted-file children and the ONNX exports); files in collection
# order (tests/conftest.py puts the end-to-end ones first), not xdist's most-tests-first
test: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile --no-loadscope-reorder

# the numerical tests once per CPU path this machine can run (ATen and oneDNN kernel ISAs; CONTRIBUTING.md)
test-cpu-paths: $(STAMP)
	PY=$(BIN)/python tools/cpu_paths.sh

clean:
	rm -rf $(VENV) data runs multirun outputs

# One entry point for set-up, tests and the quick-start sweep.
# `make test` creates .venv on first use (and again only when pyproject.toml changes).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export RAY_USAGE_STATS_ENABLED := 0
export PYTHONUNBUFFERED := 1
export OMP_WAIT_POLICY ?= PASSIVE

.PHONY: install test chaos smoke bench gpu-check clean

install: $(STAMP)

$(STAMP): pyproject.toml tools/system-deps.sh dalewm/_mkl_vendor.c
	tools/system-deps.sh
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check --upgrade pip
	$(PY) -m pip install -q --disable-pip-version-check torch==2.13.0
	$(PY) -m pip install -q --disable-pip-version-check -e '.[test]'
	$(VENV)/bin/orchestrator numerics   # probes, once, which matmul path this machine runs (dalewm/numerics.py)
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q $(PYTEST_ARGS)

# the chaos test with 20 kills (make test runs it with 5); CHAOS_SEED picks another schedule
chaos: $(STAMP)
	CHAOS_KILLS=$${CHAOS_KILLS:-20} $(PY) -m pytest -q -s tests/chaos $(PYTEST_ARGS)

smoke: $(STAMP)
	$(VENV)/bin/orchestrator sweep sweeps/smoke.yaml --store runs/smoke

bench: $(STAMP)
	for b in bench/bench_*.py; do $(PY) $$b || exit 1; done
	$(PY) bench/render_benchmarks.py   # docs/benchmarks.md from the bench/results/*.json just written

clean:
	rm -rf $(VENV) runs .pytest_cache
# on a GPU machine (no install step: it keeps the machine's CUDA torch); see bench/gpu_check.py
gpu-check:
	bash bench/gpu_check.sh $(GPU_CHECK_ARGS)

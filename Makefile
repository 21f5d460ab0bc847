# crossgrasp: two set-up commands, `make demo` and `make test`, on a fresh Debian machine.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: setup test demo bench ablation ablation-eval lint clean

setup: $(STAMP)

# Idempotent: the system packages (libusb-1.0-0; python3.X-venv when .venv must be created and
# ensurepip is missing) are installed only when missing, the venv only when pyproject.toml changed
# since the last install.
$(STAMP): pyproject.toml
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
		echo "[setup] installing Debian package libusb-1.0-0 (needed by open3d and pyrealsense2)"; \
		if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libusb-1.0-0; \
	fi
	@if ! command -v chromium >/dev/null 2>&1; then \
		echo "[setup] installing Debian package chromium (the reports' browser test, tests/test_report_browser.py)"; \
		if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium; \
	fi
	@# Debian ships ensurepip, which `python3 -m venv` needs, in the package python3.X-venv.
	@if [ ! -x $(PY) ] && ! $(PYTHON) -c 'import ensurepip' >/dev/null 2>&1; then \
		pkg="python$$($(PYTHON) -c 'import sys; print("%d.%d" % sys.version_info[:2])')-venv"; \
		echo "[setup] installing Debian package $$pkg ($(PYTHON) -m venv needs ensurepip)"; \
		if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq "$$pkg"; \
	fi
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# CPU wheel of torch first, so nothing below can pull a CUDA build.
	$(PY) -m pip install -q "torch==2.13.*"
	$(PY) -m pip install -q -e ".[dev]"
	# plotly.js's gl3d bundle, same version as the Python package's, for the HTML reports (0.7 MB a page
	# instead of 2 MB; estimator/html_report.py falls back to the full bundle without it).
	@ver=$$($(PY) -c "from plotly.offline import get_plotlyjs_version as v; print(v())") && \
	dest=$(VENV)/share/crossgrasp && tmp=$$(mktemp -d) && \
	if command -v npm >/dev/null 2>&1 && (cd $$tmp && npm pack -q "plotly.js-gl3d-dist-min@$$ver" >/dev/null) && \
		tar -xzf $$tmp/*.tgz -C $$tmp && mkdir -p $$dest && cp $$tmp/package/plotly-gl3d.min.js $$dest/; then \
		echo "[setup] plotly.js $$ver gl3d bundle in $$dest"; \
	else echo "[setup] warning: no npm or no plotly.js-gl3d-dist-min@$$ver: reports embed plotly's full bundle"; fi; \
	rm -rf $$tmp
	@touch $(STAMP)

lint: setup
	$(VENV)/bin/ruff check .

test: setup lint
	$(VENV)/bin/pytest -q $(PYTEST_ARGS)

demo: setup
	$(VENV)/bin/clutter-removal --config configs/app/mock_demo.yaml

# The commands recorded in benchmarks/RESULTS.md (about 30 min on 2 cores; the cpu dataset is most of it).
bench: setup
	$(PY) benchmarks/planning.py
	$(PY) benchmarks/world.py
	$(PY) benchmarks/backbone.py --runs 5
	$(PY) benchmarks/estimator.py --runs 5
	$(PY) benchmarks/data.py --cpu-shards 1 --workers 2
	$(PY) benchmarks/app.py --seeds 0-9
	$(PY) benchmarks/candidates.py

# Issue 17's clutter-removal benchmark on the MuJoCo mock (clutter-bench --help; --full: 100 rounds x 5 seeds).
.PHONY: bench-clutter
bench-clutter: setup
	$(VENV)/bin/clutter-bench

# The paper's Table 2 at the cpu_small size (benchmarks/ablation.py): one row per call, resumable;
# needs data/cpu (grasp-datagen --out data/cpu --preset cpu).  SEED=1 for the run-to-run spread.
ROW ?=
SEED ?= 0
ablation: setup
	@test -n "$(ROW)" || { echo "make ablation: set ROW=1..7 (the row of the paper's Table 2)"; exit 2; }
	$(PY) benchmarks/ablation.py train --row $(ROW) --seed $(SEED)

ablation-eval: setup
	$(PY) benchmarks/ablation.py eval

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache

# The single entry point: the same targets locally and in CI.
# Every target that needs Python creates .venv and installs the project into it first.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
UV_VERSION := 0.13.15
LOGS   := logs
OUT    := out

.PHONY: help venv test test-fast fuzz lint demo record replay batch bench evaluate notebooks clean

help:
	@echo "make demo    - install, record the biped logs (kept if present), replay them: out/<log>.{parquet,json,rrd,results.mcap}; says what to open"
	@echo "make test    - run the test suite (what CI runs), 2 workers"
	@echo "make test-fast - the suite without the tests marked slow (about a minute)"
	@echo "make fuzz    - the log fuzzer with FUZZ_EXAMPLES (default 2000) mutated logs instead of make test's 50"
	@echo "make lint    - ruff on all code, mypy on pipeline/"
	@echo "make record  - record every scenario and controller to logs/<scenario>_<controller>.mcap (kept if present)"
	@echo "make replay  - replay every log in logs/ to out/"
	@echo "make batch   - replay every log in logs/ in parallel (fbid batch): out/batch/<log>/, out/batch/summary.{parquet,md}"
	@echo "make bench   - speed ratios measured in one run (inverse_dynamics batched vs loop, log I/O, recording cost)"
	@echo "make evaluate  - record (or reuse) the full-length logs, replay them: out/evaluation/results.{json,md} + figures"
	@echo "make notebooks - execute notebooks/*.ipynb headless against out/evaluation (copies with outputs in out/evaluation/notebooks)"
	@echo "make clean   - remove .venv, out/ and the built extensions (logs/ stays)"

# the compiled extensions (setup.py) are built by the install: a changed source reinstalls
$(STAMP): pyproject.toml setup.py pipeline/io/_scan.c pipeline/dynamics/_kernels.c pipeline/robot/_model_pass.cpp
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@# uv (pinned) installs the same pinned versions as pip in ~5 s instead of ~70-100 s (the README's Commands);
	@# pip is the fallback wherever uv cannot be installed or fails (it compiles all the bytecode itself)
	$(PY) -m pip install --quiet uv==$(UV_VERSION) && \
		$(VENV)/bin/uv pip install --quiet --reinstall-package fbid --python $(PY) -e ".[dev,ray]" \
		|| { $(PY) -m pip install --quiet --upgrade pip && $(PY) -m pip install --quiet -e ".[dev,ray]"; }
	@# the bytecode of what the commands and the tests import, written once here (else every test worker and
	@# subprocess compiles it at its first import where PYTHONDONTWRITEBYTECODE is set): importing them writes ~3k
	@# files in ~10 s, where compiling all 10.5k files of site-packages took 22-24 s for the same test time
	env -u PYTHONDONTWRITEBYTECODE $(PY) -c "$$WARM_IMPORTS" || echo "(bytecode warm-up stopped: compiled where used)"
	touch $(STAMP)

export WARM_IMPORTS
define WARM_IMPORTS
import importlib
for m in ("pipeline.cli pipeline.bench pipeline.identify pipeline.viz.rerun pipeline.viz.live pipeline.batch.engines "
          "sims.cli sims.demo sims.evaluation.cli sims.ros_export pytest xdist xdist.plugin pytest_timeout hypothesis "
          "ray nbclient nbformat ipykernel.kernelapp pandas matplotlib.pyplot rerun pyarrow.parquet scipy.sparse "
          "scipy.linalg scipy.signal foxglove rosbags.rosbag1 rosbags.rosbag2 rosbags.typesys mcap_ros2.decoder "
          "mcap_ros2.writer").split():
    try:
        importlib.import_module(m)
    except BaseException as err:  # a module that cannot be imported here: compiled where it is used, if ever
        print(f"(bytecode: {m} not imported: {type(err).__name__})")
endef

venv: $(STAMP)

# 2 pytest-xdist workers: a module's tests stay in one worker (its module fixtures are made once), the files in
# collection order (tests/conftest.py collects the longest first; xdist would otherwise sort them by test count)
TEST_WORKERS ?= 2
XDIST := -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder
test: $(STAMP)
	$(PY) -m pytest -q $(XDIST)

test-fast: $(STAMP)
	$(PY) -m pytest -q $(XDIST) -m "not slow"

FUZZ_EXAMPLES ?= 2000
fuzz: $(STAMP)
	FBID_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest -q -s -p no:cacheprovider tests/pipeline/test_reliability.py -k fuzz

lint: $(STAMP)
	$(VENV)/bin/ruff check pipeline sims tests setup.py
	$(VENV)/bin/mypy pipeline

record: $(STAMP)
	$(VENV)/bin/fbid-sim record --out-dir $(LOGS) --skip-existing

replay: $(STAMP)
	@mkdir -p $(OUT)
	@set -e; for log in $(LOGS)/*.mcap; do \
		name=$$(basename $$log .mcap); \
		$(VENV)/bin/fbid replay $$log --quiet --table $(OUT)/$$name.parquet \
			--summary $(OUT)/$$name.json --rrd $(OUT)/$$name.rrd --mcap $(OUT)/$$name.results.mcap; \
		echo "$(OUT)/$$name.{parquet,json,rrd,results.mcap}"; \
	done

demo: $(STAMP)
	$(PY) -m sims.demo
	$(VENV)/bin/fbid-sim record biped_stand biped_squat_slow biped_squat_fast biped_knee_sparing biped_stepping \
		--out-dir $(LOGS) --skip-existing
	$(MAKE) --no-print-directory replay
	@echo
	@echo "Open what was made (biped stepping with PD+FF; any other log of $(LOGS)/ the same way):"
	@echo "  Rerun, the recording with its layout:  $(VENV)/bin/rerun $(OUT)/biped_stepping_pdff.rrd"
	@echo "  Rerun, live while it is computed:      $(VENV)/bin/fbid replay $(LOGS)/biped_stepping_pdff.mcap --spawn"
	@echo "      (on a machine without a display:  ... --serve-web, then open the URL it prints)"
	@echo "  Foxglove: open $(LOGS)/biped_stepping_pdff.mcap and $(OUT)/biped_stepping_pdff.results.mcap together,"
	@echo "      then Layout > Import from file: viz/foxglove/biped.layout.json"

batch: $(STAMP)
	$(VENV)/bin/fbid batch $(LOGS) --out $(OUT)/batch

bench: $(STAMP)
	$(PY) -m pipeline.bench
	$(PY) -m sims.run.bench --duration 3 --repeats 3
	@if ls $(LOGS)/*.mcap >/dev/null 2>&1; then \
		$(PY) -m pipeline.batch $(LOGS) --workers 1 2 --engine process ray --repeats 2; \
	else echo "(no logs in $(LOGS)/: run 'make record' for the batch speed-up)"; fi

evaluate: $(STAMP)
	$(PY) -m sims.evaluation --logs $(LOGS) --out $(OUT)/evaluation

notebooks: $(STAMP)
	@test -f $(OUT)/evaluation/results.json || $(MAKE) --no-print-directory evaluate
	$(PY) -m sims.evaluation --notebooks-only --logs $(LOGS) --out $(OUT)/evaluation

clean:
	rm -rf $(VENV) $(OUT) build pipeline/dynamics/_kernels.*.so pipeline/robot/_model_pass.*.so pipeline/io/_scan.*.so

# Two commands do all the set-up: `make run` (the main job) and `make test`.
# Both create or reuse the project-local virtual environment in .venv/.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run solve test bench bench-compare clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/lsbench run --suite quick --workers 2

solve: $(STAMP)
	$(BIN)/python scripts/main_job.py

# The browser test drives Debian's chromium (headless); install it when it is missing.
test: $(STAMP)
	command -v chromium >/dev/null 2>&1 || (apt-get update && apt-get install -y chromium)
	$(BIN)/python -m ruff check lsbench plugins tests benchmarks
	$(BIN)/python -m mypy lsbench plugins
	# Two test processes, one per core (pytest-xdist); `make bench` stays serial.
	$(BIN)/python -m pytest -n 2

bench: $(STAMP)
	$(BIN)/python -m pytest benchmarks --benchmark-only --benchmark-enable -p no:cacheprovider

# Headline benchmarks of BASE (a commit) and of the working tree, interleaved in one run;
# ratios, and exit 1 when a figure is > 20 % slower. BENCH picks another benchmark file.
BASE ?= main
ROUNDS ?= 3
bench-compare: $(STAMP)
	$(BIN)/python scripts/bench_compare.py $(BASE) --rounds $(ROUNDS) $(if $(BENCH),--bench $(BENCH))

clean:
	rm -rf $(VENV) build *.egg-info

# Two commands do all the set-up: `make run` (the main job) and `make test`.
# Both create or reuse the project-local virtual environment in .venv/, installed from the
# lock (requirements/lock.txt: every extra and the dev tools, exact versions, hashes).
# docs/development.md says when to run `make lock`.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements/lock.txt
# torch's CPU build lies in this local wheel folder on the machines lsbench targets (the
# index serves CUDA builds only); the lock names it with --find-links.
WHEELS ?= /opt/wheels
PIP_VERSION := 26.3.1
# The lock tool, in a throwaway venv of its own: nothing of it enters .venv.
UV_VERSION := 0.13.15
LOCKTOOL ?= /tmp/lsbench-locktool-$(UV_VERSION)
UV := $(LOCKTOOL)/bin/uv
# One resolution for Linux x86-64 and Python 3.11, torch held to the CPU build.
RESOLVE = --python-version 3.11 --python-platform x86_64-manylinux_2_28 \
	--find-links $(WHEELS) --constraint requirements/torch-cpu.txt

.PHONY: run solve test test-slow test-latest test-floor lock check reproduce-check bench \
	bench-compare clean

$(STAMP): $(LOCK) pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet pip==$(PIP_VERSION)
	$(BIN)/python -m pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $(STAMP)

$(UV):
	$(PYTHON) -m venv $(LOCKTOOL)
	$(LOCKTOOL)/bin/python -m pip install --quiet uv==$(UV_VERSION)

# Re-resolves pyproject.toml (every extra, the dev tools), keeping the locked versions
# that still fit; UPGRADE=1 moves every package to its newest allowed version. The new
# lock replaces the old only when scripts/check_lock.py passes it: no nvidia-* package,
# torch the local CPU wheel (by hash), every package hashed, the dev tools as pinned.
lock: $(UV)
	test ! -f $(LOCK) || cp $(LOCK) $(LOCK).new
	$(UV) pip compile pyproject.toml --all-extras $(RESOLVE) --generate-hashes \
		--emit-find-links --custom-compile-command 'make lock' $(if $(UPGRADE),--upgrade) \
		--quiet -o $(LOCK).new
	$(PYTHON) scripts/check_lock.py $(LOCK).new --wheels $(WHEELS) || \
		{ echo "make lock: REFUSED, $(LOCK) is unchanged (see above)" >&2; \
		  rm -f $(LOCK).new; exit 1; }
	mv $(LOCK).new $(LOCK)

run: $(STAMP)
	$(BIN)/lsbench run --suite quick --workers 2

solve: $(STAMP)
	$(BIN)/python scripts/main_job.py

# The browser test drives Debian's chromium (headless); install it when it is missing.
test: $(STAMP)
	command -v chromium >/dev/null 2>&1 || (apt-get update && apt-get install -y chromium)
	$(BIN)/python -m ruff check lsbench plugins tests benchmarks
	$(BIN)/python -m mypy lsbench plugins
	$(BIN)/lint-imports --no-cache --no-logo
	# Two test processes, one per core (pytest-xdist); `make bench` stays serial.
	$(BIN)/python -m pytest -n 2

# What `make test` leaves out, and CI runs after it: whole runs in subprocesses, a fresh
# venv without extras (tests marked slow), and the committed boards reproduced.
test-slow: $(STAMP)
	$(BIN)/python -m pytest -n 2 -m slow

check: test test-slow reproduce-check

# The checks of `make test` on the newest versions pyproject.toml allows (the dev tools
# unpinned), in a throwaway venv: where a new mypy's or ruff's complaints show up first.
# Non-blocking: nothing depends on it, and `make test` never installs from it. torch stays
# the local CPU build (a newer torch would come from the index as a CUDA build).
LATEST := .venv-latest
test-latest: $(UV)
	rm -rf $(LATEST) && $(PYTHON) -m venv $(LATEST)
	$(UV) pip install --python $(LATEST)/bin/python --quiet --upgrade \
		--find-links $(WHEELS) --constraint requirements/torch-cpu.txt \
		-e '.[all]' $$($(PYTHON) scripts/check_lock.py --dev-tools)
	@echo "test-latest: where the newest allowed versions differ from the lock:"
	@$(LATEST)/bin/python scripts/check_lock.py --installed | sed 's/^/  /'
	status=0; \
	$(LATEST)/bin/python -m ruff check lsbench plugins tests benchmarks || status=1; \
	$(LATEST)/bin/python -m mypy --cache-dir $(LATEST)/mypy-cache lsbench plugins || status=1; \
	$(LATEST)/bin/lint-imports --no-cache --no-logo || status=1; \
	$(LATEST)/bin/python -m pytest -n 2 -p no:cacheprovider || status=1; \
	exit $$status

# The test suite at the floors of pyproject.toml's ranges (each direct requirement at its
# lowest allowed version: uv's lowest-direct resolution, written to $(FLOOR)/floor.txt).
FLOOR := .venv-floor
test-floor: $(UV)
	rm -rf $(FLOOR) && $(PYTHON) -m venv $(FLOOR)
	$(UV) pip compile pyproject.toml --all-extras $(RESOLVE) --resolution lowest-direct \
		--quiet --no-header -o $(FLOOR)/floor.txt
	$(UV) pip install --python $(FLOOR)/bin/python --quiet --find-links $(WHEELS) \
		-r $(FLOOR)/floor.txt
	$(UV) pip install --python $(FLOOR)/bin/python --quiet --no-deps -e .
	$(FLOOR)/bin/python -m pytest -n 2 -p no:cacheprovider

# Emulates other machines: the committed boards reproduce within their declared
# tolerances on code paths this machine does not take by default. LSBENCH_NO_JIT=1 sums
# the solver and the loops in numpy's order, and labels its own data (a fresh
# LSBENCH_DATA), as another CPU would; MKL_CBWR=COMPATIBLE ONEDNN_MAX_CPU_ISA=SSE41 move
# torch's MKL and oneDNN kernels to another instruction set. The paper board's accuracy
# cells run from its checkpoints under both; the quick board's numeric cells (no cost
# task: it only measures the machine) with the JIT off, the adaptive task included for the
# four numeric rows (the learned ones would be refitted: quick ships no checkpoints, so
# its learned rows are skipped there, which --allow-skip accepts).
REPRODUCE = $(BIN)/lsbench reproduce --quiet --format md --workers 2
reproduce-check: $(STAMP)
	data=$$(mktemp -d) && trap 'rm -rf "$$data"' EXIT && \
	LSBENCH_NO_JIT=1 LSBENCH_DATA="$$data" $(REPRODUCE) leaderboards/paper --task accuracy && \
	LSBENCH_NO_JIT=1 LSBENCH_DATA="$$data" $(REPRODUCE) leaderboards/quick --allow-skip \
		--task accuracy --task lipschitz --task closed-loop && \
	LSBENCH_NO_JIT=1 LSBENCH_DATA="$$data" $(REPRODUCE) leaderboards/quick \
		--task adaptive --approximator newton --approximator euler-lotka \
		--approximator bisection --approximator chebyshev
	MKL_CBWR=COMPATIBLE ONEDNN_MAX_CPU_ISA=SSE41 $(REPRODUCE) leaderboards/paper --task accuracy

bench: $(STAMP)
	$(BIN)/python -m pytest benchmarks --benchmark-only --benchmark-enable -p no:cacheprovider

# Headline benchmarks of BASE (a commit) and of the working tree, interleaved in one run;
# ratios, and exit 1 when a figure is > 20 % slower. BENCH picks another benchmark file.
BASE ?= main
ROUNDS ?= 3
bench-compare: $(STAMP)
	$(BIN)/python scripts/bench_compare.py $(BASE) --rounds $(ROUNDS) $(if $(BENCH),--bench $(BENCH))

clean:
	rm -rf $(VENV) $(LATEST) $(FLOOR) build *.egg-info

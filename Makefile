# Two commands do all the set-up: `make run` (the main job) and `make test`.
# Both create or reuse the project-local virtual environment in .venv/.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run solve test test-slow check reproduce-check bench bench-compare clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[all,dev]'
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
	$(BIN)/lint-imports --no-cache --no-logo
	# Two test processes, one per core (pytest-xdist); `make bench` stays serial.
	$(BIN)/python -m pytest -n 2

# What `make test` leaves out, and CI runs after it: whole runs in subprocesses, a fresh
# venv without extras (tests marked slow), and the committed boards reproduced.
test-slow: $(STAMP)
	$(BIN)/python -m pytest -n 2 -m slow

check: test test-slow reproduce-check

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
	rm -rf $(VENV) build *.egg-info

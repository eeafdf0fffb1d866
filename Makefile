# coopmanip: the two commands a newcomer needs are `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= results

.PHONY: run test bench lint format clean venv

# Python writes the bytecode of each module it imports (.pyc, beside it in .venv and src),
# as it does by default, also where the environment turns that off (PYTHONDONTWRITEBYTECODE,
# common in container images): without it every new process compiles every module it
# imports again, measured 7.8 s against 2.2 s to import coopmanip, numba, matplotlib and
# pandas; the test suite starts dozens of processes (robots, campaign workers, CLI runs).
unexport PYTHONDONTWRITEBYTECODE

# Installs $(1) into the venv in one resolver run. The venv is made without pip (Python's
# ensurepip takes about 6 s); the host's pip puts uv into it (a few seconds), and uv
# resolves and downloads in parallel, pip included: a fresh clone installs the test
# extras in about a third of pip's time. Where that cannot be had (no pip on the host,
# or one older than 22.3, without --python), the venv gets its own pip and pip does the
# same install. Neither byte-compiles at install: a module is compiled when first
# imported (see above).
define install
	$(PYTHON) -m venv --without-pip $(VENV)
	{ $(PYTHON) -m pip --python $(PY) install -q --disable-pip-version-check 'uv>=0.4' >/dev/null 2>&1 \
	  && $(VENV)/bin/uv pip install -q --python $(PY) pip $(1); } \
	|| { $(PY) -m ensurepip --default-pip >/dev/null && \
	     $(PY) -m pip install -q --no-compile --disable-pip-version-check $(1); }
endef

$(VENV)/.installed: pyproject.toml
	$(call install,-e .)
	touch $@

# one install for the package and the test extras (a fresh clone needs no second pass)
$(VENV)/.installed-test: pyproject.toml
	$(call install,-e '.[test]')
	touch $@ $(VENV)/.installed

venv: $(VENV)/.installed

run: $(VENV)/.installed
	$(VENV)/bin/coopmanip reproduce --out $(OUT)

# The kernels are compiled into the numba cache first (the engine's loop in one process,
# the kernels Python enters directly in another), before the test workers start, so the
# workers (and the coopmanip processes tests start) load the kernels instead of each
# compiling them. The type check starts at the same time at the lowest CPU priority: it
# gets the cycles the compilation and the test workers leave idle (the workers wait on
# real-time runs and child processes), and its report comes after the tests. Workers take
# one test at a time, in the order tests/conftest.py sets (long tests first), so none of
# them ends the run alone; tests of one xdist_group (sharing an expensive run) go to the
# same worker; the ten longest are listed at the end. The recipe fails if the
# compilation, a test or the type check fails; interrupted, it stops the processes it started.
test: $(VENV)/.installed-test
	$(VENV)/bin/ruff check src tests benchmarks
	@nice -n 19 $(VENV)/bin/mypy > $(VENV)/mypy.log 2>&1 & types=$$!; \
	trap 'kill $$types $$entries 2>/dev/null; exit 130' INT TERM; \
	$(PY) -c "from coopmanip.campaign.trial import warm_up; warm_up(entry_points=True, strict=True)" & \
	entries=$$!; \
	$(PY) -c "from coopmanip.campaign.trial import warm_up; warm_up(helper=False, strict=True, share=True)"; warm=$$?; \
	wait $$entries || warm=1; \
	status=0; \
	if test $$warm -eq 0; then \
	  $(PY) -m pytest -q -n auto --dist loadgroup --no-loadscope-reorder --durations=10 || status=$$?; \
	else echo "make test: compiling the kernels failed (above); no test was run"; status=1; fi; \
	wait $$types || { status=1; echo "make test: the type check (mypy) failed:"; }; \
	cat $(VENV)/mypy.log; \
	exit $$status

bench: $(VENV)/.installed-test
	$(PY) benchmarks/run_all.py

lint: $(VENV)/.installed-test
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

format: $(VENV)/.installed-test
	$(VENV)/bin/ruff format src tests benchmarks
	$(VENV)/bin/ruff check --fix src tests benchmarks

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info .pytest_cache results

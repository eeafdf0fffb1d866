# coopmanip: the two commands a newcomer needs are `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= results

.PHONY: run test bench lint format clean venv

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --no-compile --disable-pip-version-check -e .
	touch $@

# one pip run for the package and the test extras (a fresh clone needs no second pass);
# --no-compile: modules are byte-compiled when first imported, not all at install (half
# the install time)
$(VENV)/.installed-test: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --no-compile --disable-pip-version-check -e '.[test]'
	touch $@ $(VENV)/.installed

venv: $(VENV)/.installed

run: $(VENV)/.installed
	$(VENV)/bin/coopmanip reproduce --out $(OUT)

# the type check runs beside the one compilation of the kernels into the numba cache,
# before the test workers start, so the workers (and the coopmanip processes tests start)
# load the kernels instead of each compiling them
test: $(VENV)/.installed-test
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/mypy & types=$$!; \
	$(PY) -c "from coopmanip.campaign.trial import warm_up; warm_up()"; warm=$$?; \
	wait $$types && test $$warm -eq 0
	$(PY) -m pytest -q -n auto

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

# pfemx — the two commands a newcomer needs: `make demo` and `make test`.
# Both create .venv (Python >= 3.12) with the DOLFINx 0.11 wheel and pfemx, if not there yet.
PYTHON ?= $(shell scripts/find-python)
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.pfemx-installed

.PHONY: install demo demo-cook test test-slow bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@test -n "$(PYTHON)" || { echo "no Python >= 3.12 found"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[wheel,dev]"
	@touch $@

# main demo: a coarse 3D orthogonal cut of Ti6Al4V (seed §4.3), forces/sections/table in results/cutting
demo: $(STAMP)
	$(BIN)/python demos/cutting_ti6al4v/run_cutting.py --case 3d --out results/cutting

# Cook's membrane, three formulations, table + PNG in results/cook (the previous main demo)
demo-cook: $(STAMP)
	$(BIN)/python demos/cook_membrane/demo_cook.py --out results/cook

# whole default suite, serial, plus the tests that launch `mpiexec -n 2`
test: $(STAMP)
	$(BIN)/python -m pytest -q -ra

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -ra -m slow

bench: $(STAMP)
	$(BIN)/python bench/cook_cost.py --out results/bench

clean:
	rm -rf $(VENV) results

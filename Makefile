# pfemx — the two commands a newcomer needs: `make demo` and `make test`.
# Both create .venv (Python >= 3.12) with the DOLFINx 0.11 wheel and pfemx, if not there yet.
# The versions are those of constraints.txt (the set the suite last passed with): `make lock`
# refreshes it, `make install CONSTRAINTS=` installs without it.
PYTHON ?= $(shell scripts/find-python)
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.pfemx-installed
CONSTRAINTS ?= constraints.txt

.PHONY: install lock demo demo-cook test test-perturbed test-slow bench clean

install: $(STAMP)

$(STAMP): pyproject.toml $(CONSTRAINTS)
	@test -n "$(PYTHON)" || { echo "no Python >= 3.12 found"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q $(if $(CONSTRAINTS),-c $(CONSTRAINTS)) -e ".[wheel,dev]"
	@touch $@

# constraints.txt from the newest versions pyproject.toml allows (run `make test` before committing it)
lock:
	@test -n "$(PYTHON)" || { echo "no Python >= 3.12 found"; exit 1; }
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q --upgrade pip
	.venv-lock/bin/python -m pip install -q -e ".[wheel,dev]"
	{ sed -n '/^#/p' constraints.txt; .venv-lock/bin/python -m pip freeze --exclude-editable | grep -vi '^pfemx'; } > constraints.new
	mv constraints.new constraints.txt && rm -rf .venv-lock
	@echo "constraints.txt refreshed: now rm -rf $(VENV) && make test"

# main demo: a coarse 3D orthogonal cut of Ti6Al4V (seed §4.3), forces/sections/table in results/cutting
demo: $(STAMP)
	$(BIN)/python demos/cutting_ti6al4v/run_cutting.py --case 3d --out results/cutting

# Cook's membrane, three formulations, table + PNG in results/cook (the previous main demo)
demo-cook: $(STAMP)
	$(BIN)/python demos/cook_membrane/demo_cook.py --out results/cook

# whole default suite, serial, plus the tests that launch `mpiexec -n 2`
test: $(STAMP)
	$(BIN)/python -m pytest -q -ra

# the same suite with every scene's time step shifted by 3 units in the last place: what the
# tests assert must not depend on the last bits of floating point
test-perturbed: $(STAMP)
	$(BIN)/python -m pytest -q -ra --dt-ulps 3

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -ra -m slow

bench: $(STAMP)
	$(BIN)/python bench/cook_cost.py --out results/bench

clean:
	rm -rf $(VENV) results

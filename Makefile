# Developer entry points. Everything installs into ./.venv with the
# constraints file, which pins torch==2.13.0 (see constraints.txt).

# Interpreter used to create the venv: python3.11 if present, else python3.
# Override with e.g. `make venv PY=/usr/bin/python3.12`.
PY ?= $(shell command -v python3.11 >/dev/null 2>&1 && echo python3.11 || echo python3)

VENV        := .venv
VENV_PY     := $(VENV)/bin/python
VENV_PIP    := $(VENV)/bin/pip
STAMP       := $(VENV)/.installed
CONSTRAINTS := constraints.txt
EXTRAS      := dev,train,distributed,docs

# Local wheel directory holding the CPU build of torch 2.13.0 on this kind of
# machine. PyPI's torch 2.13.0 is the CUDA build (with several GB of nvidia-*
# dependencies), so the local one is passed explicitly rather than relying on
# the machine's pip configuration. Ignored when the directory does not exist.
WHEELS_DIR  ?= /opt/wheels
FIND_LINKS  := $(if $(wildcard $(WHEELS_DIR)/torch-*.whl),--find-links $(WHEELS_DIR))

# Extra arguments for pytest, e.g. `make test PYTEST_ARGS='-m "not slow" -x'`.
PYTEST_ARGS ?=
# Set to 1 to treat pytest exit status 5 ("no tests collected") as success.
PYTEST_NO_TESTS_OK ?= 0

TEST_ENV := MPLBACKEND=Agg SDL_VIDEODRIVER=dummy

.PHONY: venv run test test-fast docs wheel-check figures results bench clean distclean

venv: $(STAMP)

$(VENV_PY):
	$(PY) -m venv $(VENV)

# Re-runs the install only when pyproject.toml or constraints.txt change
# (or the venv is new).
$(STAMP): pyproject.toml $(CONSTRAINTS) Makefile | $(VENV_PY)
	$(VENV_PY) -m pip install --upgrade pip
	$(VENV_PIP) install -c $(CONSTRAINTS) $(FIND_LINKS) -e ".[$(EXTRAS)]"
	touch $@

run: venv
	$(VENV)/bin/voroflock run paper-fig3 --out runs/default

test: venv
	@rc=0; $(TEST_ENV) $(VENV_PY) -m pytest $(PYTEST_ARGS) || rc=$$?; \
	if [ $$rc -eq 5 ] && [ "$(PYTEST_NO_TESTS_OK)" = 1 ]; then \
		echo "WARNING: pytest collected no tests (exit 5); accepted because PYTEST_NO_TESTS_OK=1"; \
		rc=0; \
	fi; \
	exit $$rc

# The everyday tier: everything but the tests marked slow (a few minutes on 2 cores).
test-fast: venv
	$(TEST_ENV) $(VENV_PY) -m pytest -m "not slow" $(PYTEST_ARGS)

# The docs site (Sphinx; reference pages generated from the code), warnings as errors.
docs: venv
	$(TEST_ENV) $(VENV)/bin/sphinx-build -W --keep-going -b html -q docs build/docs
	@echo "docs: build/docs/index.html"

# Build the wheel, install it alone into a clean venv (no source tree on the path) and run the
# default scenario and a shipped model from it.
wheel-check: venv
	rm -rf build/wheel-check build/lib build/bdist.* && mkdir -p build/wheel-check
	$(VENV_PIP) wheel --no-deps --no-build-isolation -w build/wheel-check/dist .
	$(PY) -m venv build/wheel-check/venv
	build/wheel-check/venv/bin/pip install -q -c $(CONSTRAINTS) $(FIND_LINKS) \
		"$$(ls build/wheel-check/dist/voroflock_env-*.whl)[train]"
	cd build/wheel-check && MPLBACKEND=Agg venv/bin/voroflock --version
	cd build/wheel-check && MPLBACKEND=Agg venv/bin/voroflock run paper-fig3 --render none --quiet --out run-default
	cd build/wheel-check && MPLBACKEND=Agg venv/bin/voroflock run random --policy ppo+filter --steps 60 --render none --quiet --out run-ppo
	@echo "wheel-check: ok"

figures: venv
	$(TEST_ENV) $(VENV_PY) docs/make_paper_figures.py
	$(TEST_ENV) $(VENV_PY) docs/make_fig5.py

# Every table of docs/results/ from scratch (about an hour on 2 cores): each page names the
# command of its own table; the outputs go under runs/results/ (ignored by git).
VF := $(TEST_ENV) $(VENV)/bin/voroflock
results: venv
	$(VF) benchmark --scenarios paper-fig3 paper-fig4 paper-fig6 --policies voronoi:paper,voronoi \
		--episodes 1 --out runs/results/paper --quiet
	$(VF) benchmark --scenarios paper-fig3 paper-fig4 two-gaps \
		--policies voronoi:paper,voronoi:progress,ppo,ppo+filter --episodes 1 --out runs/results/learned/fixed --quiet
	$(VF) benchmark --backend ray --scenarios corridor u-trap forest random stars families heldout-gaps \
		heldout-corridor heldout-trap heldout-forest heldout-mixed \
		--policies voronoi:paper,voronoi:progress,ppo,ppo+filter --episodes 10 --out runs/results/learned/seeded --quiet
	$(TEST_ENV) $(VENV_PY) docs/learned_tables.py runs/results/learned/fixed/results.json \
		runs/results/learned/seeded/results.json --bounds
	$(VF) benchmark --backend ray --scenarios car-paper-fig3 car-corridor car-two-gaps car-u-trap car-forest car-random \
		--policies voronoi:car-queue,ppo+filter --episodes 5 --out runs/results/cars --quiet
	$(TEST_ENV) $(VENV_PY) benchmarks/env_speed.py
	$(TEST_ENV) $(VENV_PY) benchmarks/controller_speed.py

bench: venv
	@set -e; for f in benchmarks/*.py; do \
		[ -e "$$f" ] || { echo "no benchmarks/*.py found"; break; }; \
		echo "== $$f"; \
		$(TEST_ENV) $(VENV_PY) "$$f"; \
	done

# Build artefacts and caches (keeps .venv and runs/).
clean:
	rm -rf build dist *.egg-info .pytest_cache .hypothesis
	find . -path ./$(VENV) -prune -o -type d -name __pycache__ -prune -exec rm -rf {} +

# Everything clean removes, plus the virtualenv and run outputs.
distclean: clean
	rm -rf $(VENV) runs

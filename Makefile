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
EXTRAS      := dev,train,distributed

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

.PHONY: venv run test figures bench clean distclean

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

figures: venv
	$(TEST_ENV) $(VENV_PY) docs/make_paper_figures.py
	$(TEST_ENV) $(VENV_PY) docs/make_fig5.py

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

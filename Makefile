# pyphia_lite -- the two commands: `make demo` and `make test`; `make docs` builds the
# documentation site, `make notebooks` opens the tutorials in JupyterLab.
# Each target creates .venv with python3 -m venv when missing and installs the
# package (building the C kernels) with its test extras; re-running is quick:
# pip runs again only when the build inputs changed.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.pyphia-installed
BUILD_INPUTS := setup.py pyproject.toml $(wildcard csrc/*.c csrc/*.h csrc/*.py) pyphia_lite/_sourcehash.py

.PHONY: demo test test-all bench install lint clean docs notebooks

$(PY):
	@echo "== setting up $(VENV): a virtual environment, the dependencies and the C kernels (once; about 2 min on 2 quiet cores, longer on a busy machine) ..."
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(STAMP): $(PY) $(BUILD_INPUTS)
	@echo "== installing pyphia_lite into $(VENV) and compiling csrc/*.c (about 1.5 min; again only when the build inputs change) ..."
	$(PY) -m pip install -q setuptools wheel cffi
	$(PY) -m pip install -q --no-build-isolation -e ".[test]"
	@touch $(STAMP)

install: $(STAMP)

# a coupled scene, small: a shock tube whose left part is an Euler mesh and right part SPH
# particles (waves and matter cross the interface at x = 0.6), drawn with the exact solution
demo: $(STAMP)
	$(PY) -m pyphia_lite run coupled_riemann --snapshots 20 --out out/demo.h5 --plot out/demo.png --gif out/demo.gif

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

test-all: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

# the site: API pages from the docstrings, the design notes, the tutorials executed by a
# Jupyter kernel (myst-nb; cached in docs/_build/.jupyter_cache, so only a changed
# notebook runs again); a warning or a broken cross-reference fails the build
docs: $(STAMP)
	$(PY) -m sphinx -b html -W --keep-going docs docs/_build/html
	@echo "== the site: docs/_build/html/index.html"

# JupyterLab from the `notebooks` extra (installed once, read from pyproject.toml), opened
# on tutorials/ with this venv's kernel; JUPYTER_ARGS="--no-browser" on a remote machine.
# JupyterLab refuses to run as root unless told: containers and CI machines often are root.
NB_STAMP := $(VENV)/.pyphia-notebooks
JUPYTER_ARGS ?=
JUPYTER_ROOT := $(if $(filter 0,$(shell id -u)),--allow-root)
$(NB_STAMP): $(STAMP) pyproject.toml
	@echo "== installing JupyterLab into $(VENV) (the notebooks extra; once) ..."
	$(PY) -c "import tomllib; print(*tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']['notebooks'], sep='\n')" > $(VENV)/notebooks-requirements.txt
	$(PY) -m pip install -q -r $(VENV)/notebooks-requirements.txt
	@touch $(NB_STAMP)

notebooks: $(NB_STAMP)
	$(VENV)/bin/jupyter lab --notebook-dir=tutorials $(JUPYTER_ROOT) $(JUPYTER_ARGS)

lint: $(STAMP)
	$(PY) -m ruff check .

clean:
	rm -rf build dist *.egg-info pyphia_lite/_kernels*.so out docs/_build

# tpf: two commands do all the set-up on a fresh machine.
#   make book   install, execute every chapter, build the HTML book
#   make test   install, run pytest and nbval over the chapters
# Everything is installed into .venv from requirements.lock (PyPI only).

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test pytest nbval book check-book bench data clean

install: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -c "import tpf, numpy, scipy, numba, filterpy, rerun, nbval"
	touch $(STAMP)

test: install pytest nbval

pytest: install
	MPLBACKEND=Agg $(PY) -m pytest tests -q

nbval: install
	cd book && MPLBACKEND=Agg ../$(PY) -m pytest --nbval-lax -q -p no:cacheprovider $$(ls *.ipynb)

book: install
	@# the inline backend, so that chapters executed by the build keep their figures
	MPLBACKEND=module://matplotlib_inline.backend_inline $(VENV)/bin/jupyter-book build book --all -W --keep-going
	@echo "Open book/_build/html/index.html"

check-book: book
	@command -v chromium >/dev/null || { echo "installing Debian's chromium for the browser check"; \
	  (apt-get update -qq && apt-get install -y -qq chromium) >/dev/null; }
	MPLBACKEND=Agg $(PY) -m pytest -q tests/browser

bench: install
	$(PY) -m tpf bench

data: install
	$(PY) -m tpf generate-data tpf/data/identification --seed 0 --force

clean:
	rm -rf book/_build .pytest_cache

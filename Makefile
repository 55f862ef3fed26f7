# tpf: two commands do all the set-up on a fresh machine.
#   make book   install, execute the chapters whose code or library changed, build the HTML book
#   make test   install, run pytest and nbval over the chapters (two workers each: WORKERS=2)
#   make lab    install JupyterLab too, and open the book's chapters in it
#   make test-python   pytest on every Python 3.11, 3.12, 3.13 found (fresh venvs, non-editable)
#   make test-no-avx512   make test's checks with NumPy's AVX-512 kernels off
# The book's studies, one command each (python -m tpfbook COMMAND; README "Where the studies live"):
#   make sweep  make bench  make faults   print the study (BOOK_ARGS=--json for its JSON)
#   make bounds  make monte-carlo  make book-reproducibility   recompute a stored result in book/data
# Everything is installed into .venv from requirements.lock (PyPI only);
# `make lab` adds requirements-lab.lock.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test pytest nbval book book-cold book-reproducibility check-book bench sweep faults bounds monte-carlo \
        data clean lab test-python test-no-avx512

install: $(STAMP)

$(STAMP): pyproject.toml book/pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	@# the lock pins setuptools: venvs of Python 3.12+ have none, and the editable install needs it
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e book   # tpfbook: the book's studies (api page, python -m tpfbook)
	$(PY) -c "import tpf, tpfbook, numpy, scipy, numba, filterpy, rerun, nbval"
	touch $(STAMP)

test: install pytest nbval

# The same tests with NumPy's AVX-512 kernels switched off (they round exp, log and pow differently):
# on an AVX-512 machine this is the other half of the reproducibility check (see README).
NO_AVX512 := X86_V4 AVX512_ICL AVX512_SPR
test-no-avx512: install
	NPY_DISABLE_CPU_FEATURES="$(NO_AVX512)" $(MAKE) --no-print-directory pytest nbval

# JupyterLab and the rerun viewer's notebook widget, served from the installed
# package's own files (no network): `make lab RERUN_NOTEBOOK_ASSET=inline` when
# the browser is not on this machine. As root (a container) JupyterLab needs --allow-root.
LAB_STAMP := $(VENV)/.lab-installed
RERUN_NOTEBOOK_ASSET ?= serve-local
LAB_ARGS ?=

$(LAB_STAMP): $(STAMP) requirements-lab.lock
	$(PY) -m pip install --quiet -r requirements-lab.lock
	touch $(LAB_STAMP)

lab: $(LAB_STAMP)
	RERUN_NOTEBOOK_ASSET=$(RERUN_NOTEBOOK_ASSET) $(VENV)/bin/jupyter lab --ServerApp.root_dir=book \
	  $(if $(filter 0,$(shell id -u)),--allow-root) $(LAB_ARGS)

test-python:
	tools/test-python.sh $(TEST_PYTHONS)

# pytest and nbval run on $(WORKERS) pytest-xdist workers. --dist loadscope keeps a test module (and
# its module-scoped fixtures) on one worker, and a chapter's cells in order on one worker (nbval
# needs that: they share its kernel); the chapters are handed out longest first.
WORKERS ?= 2
XDIST    = -n $(WORKERS) --dist loadscope

pytest: install
	MPLBACKEND=Agg $(PY) -m pytest tests -q $(XDIST) --durations=25

nbval: install
	cd book && MPLBACKEND=Agg $(abspath $(PY)) -m pytest --nbval-lax -q -p no:cacheprovider $(XDIST) --durations=15 \
	  $$($(abspath $(PY)) ../tools/execute_chapters.py . --print-order)

# Chapters are executed through jupyter-cache (book/_config.yml: execute_notebooks: cache): a chapter
# whose code is unchanged is not executed again. tools/execute_chapters.py executes the chapters
# missing from the cache first, $(WORKERS) at a time, and stores them where the build looks them
# up; a cell error stops it, and a cell's stderr still fails the build (myst-nb checks the cached
# outputs it renders). The cache knows only the chapters' code, so it is
# cleared whenever anything they import or read changes: the library (tpf/, its data included), the
# book's helpers and stored results (book/tpfbook, book/data, book/_ext, book/*.py) or the pinned
# versions. `--all` re-reads every page, so that a warning anywhere still fails the build.
BOOK_CACHE  := book/_build/.jupyter_cache
BOOK_HASH   := book/_build/.source-hash
BOOK_INPUTS  = $(shell find tpf book/tpfbook book/_ext book/data -type f -not -path '*/__pycache__/*' \
                 -not -name '*.pyc' 2>/dev/null | LC_ALL=C sort) $(wildcard book/*.py) requirements.lock

book: install
	@mkdir -p book/_build
	@hash=$$(cat $(BOOK_INPUTS) | sha256sum | cut -c1-16); \
	if [ "$$(cat $(BOOK_HASH) 2>/dev/null)" != "$$hash" ]; then \
	  [ -d $(BOOK_CACHE) ] && echo "library, helpers or stored results changed: clearing $(BOOK_CACHE)"; \
	  rm -rf $(BOOK_CACHE); echo "$$hash" > $(BOOK_HASH); \
	fi
	@# the inline backend, so that executed chapters keep their figures
	MPLBACKEND=module://matplotlib_inline.backend_inline $(PY) tools/execute_chapters.py book \
	  --jobs $(WORKERS) --cache $(BOOK_CACHE)
	MPLBACKEND=module://matplotlib_inline.backend_inline $(VENV)/bin/jupyter-book build book --all -W --keep-going
	@echo "Open book/_build/html/index.html"

# Execute every chapter again, whatever the cache holds.
book-cold:
	rm -rf $(BOOK_CACHE) $(BOOK_HASH)
	$(MAKE) --no-print-directory book

# The book's studies: python -m tpfbook COMMAND from book/ (tpfbook beside the chapters, whatever is installed).
TPFBOOK  = cd book && $(abspath $(PY)) -m tpfbook
BOOK_ARGS ?=

# The stored reproducibility measurement of the appendix (a few minutes; its test recomputes a part).
book-reproducibility: install
	$(TPFBOOK) reproducibility --force

# The stored achievable bounds, book/data/bounds/bounds.json (CasADi + IPOPT, about 1.5 minutes).
bounds: install
	$(TPFBOOK) bounds --force

# The stored Monte Carlo of the single-run and the predictive controllers, book/data/robustness (minutes).
monte-carlo: install
	$(TPFBOOK) monte-carlo --force
	$(TPFBOOK) monte-carlo --predictive --force

# The frequency sweep and the fault-scenario suite, printed.
sweep: install
	$(TPFBOOK) sweep $(BOOK_ARGS)

faults: install
	$(TPFBOOK) faults $(BOOK_ARGS)

check-book: book
	@command -v chromium >/dev/null || { echo "installing Debian's chromium for the browser check"; \
	  (apt-get update -qq && apt-get install -y -qq chromium) >/dev/null; }
	MPLBACKEND=Agg $(PY) -m pytest -q tests/browser

# Median wall times: a 100 s closed loop, a batch of 1,000, the controllers' step, `import tpf`.
bench: install
	$(TPFBOOK) bench $(BOOK_ARGS)

data: install
	$(PY) -m tpf generate-data tpf/data/identification --seed 0 --force

clean:
	rm -rf book/_build .pytest_cache .venv-test

# The two commands of the README: `make demo` (a first comparison of the learners) and `make test`
# (the whole test suite, on every core); `make test-fast` runs the unit and the fast integration
# tests (no end-to-end runs), `make lint` runs ruff (also part of `make test`), `make docs` builds the documentation
# site into docs/_build/html (installing the `docs` extra only). The property tests (hypothesis) draw
# the same examples on every run (tests/conftest.py's "ci" profile: a random draw never blocks a
# landing); `make fuzz` runs only them, with fresh random examples, FUZZ times as many per test
# (default 10; minutes).
# Each creates the virtual environment .venv if it is missing and installs what it needs, once per
# version of pyproject.toml (a stamp file in .venv keyed on its hash); a second run goes straight
# to the job.
#   make demo                            computes the comparison, or replays the runs saved by an earlier demo
#   make demo ARGS="--fresh"             computes every run again
#   make test ARGS="-x tests/integration/test_env_api.py"   extra arguments for pytest
#   make fuzz FUZZ=50 ARGS="tests/unit"  the property tests of tests/unit, 50 times their examples

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
HASH := $(shell sha256sum pyproject.toml | cut -c1-16)
STAMP := $(VENV)/.installed-$(HASH)
DEMO_STAMP := $(VENV)/.demo-installed-$(HASH)
DOCS_STAMP := $(VENV)/.docs-installed-$(HASH)
# The CPU build this machine holds; any other torch (pulled in by stable-baselines3) downloads several GB.
TORCH := torch==2.13.0
# The demo: the recommended learner, the paper's two and random search; 3 seeds x 50 trials.
DEMO := benchmarks/compare_agents.py --quick --agents best mes gpucb random --out results/demo

# pytest's workers: one per core (pytest-xdist); `make test JOBS=0` runs in one process.
JOBS ?= auto
# make fuzz: examples per property test, times the count the test sets.
FUZZ ?= 10

.PHONY: demo test test-fast fuzz lint docs install install-demo install-docs
demo: $(DEMO_STAMP)
	$(PY) $(DEMO) $(ARGS)

test: $(STAMP) lint
	$(PY) -m pytest -q -n $(JOBS) --dist loadgroup $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test-fast: $(STAMP)
	$(PY) -m pytest -q -n $(JOBS) --dist loadgroup -m "not e2e and not slow" $(ARGS)

fuzz: $(STAMP)
	$(PY) -m pytest -q -n $(JOBS) --dist loadgroup -m hypothesis --hypothesis-profile=fuzz --fuzz-factor=$(FUZZ) $(ARGS)

docs: $(DOCS_STAMP)
	$(PY) -m sphinx -W --keep-going -q -b html docs docs/_build/html

install: $(STAMP)

install-demo: $(DEMO_STAMP)

install-docs: $(DOCS_STAMP)

$(STAMP): | $(PY)
	$(PY) -m pip install --quiet $(TORCH)
	$(PY) -m pip install --quiet -e ".[all]"
	rm -f $(VENV)/.installed-*
	touch $@

# Only what the demo needs (no torch), then the first trial, which compiles the simulation
# kernel into the per-user cache (about 20 s of CPU, once per installation).
$(DEMO_STAMP): | $(PY)
	$(PY) -m pip install --quiet -e ".[demo]"
	$(PY) -c "import gymnasium as gym, iac_gym; gym.make('TwoLinkISS-v0').unwrapped.simulate([0.0, 0.0])"
	rm -f $(VENV)/.demo-installed-*
	touch $@

# Only what the site needs: the package (autodoc imports it) and the `docs` extra; the optional
# learners' libraries are mocked for autodoc (docs/conf.py).
$(DOCS_STAMP): | $(PY)
	$(PY) -m pip install --quiet -e ".[docs]"
	rm -f $(VENV)/.docs-installed-*
	touch $@

$(PY):
	$(PYTHON) -m venv $(VENV)

# armstack: two commands set up everything on a fresh machine.
#   make demo   create .venv if missing, install, summarise the UR5 model, run the
#               double-pendulum swing-up -> out/ (see out/index.html)
#   make test   same venv, run the whole test suite on every core (pytest -n auto, pytest-xdist;
#               1508 tests, 5.5-6 min end to end on a fresh clone, 2 cores; README.md says more)
#   make test-quick   the suite without the tests marked slow (pytest -n auto -m "not slow")
# Python writes its bytecode caches (.pyc) here even where the environment says
# not to (PYTHONDONTWRITEBYTECODE, set in many container images): every process
# of the demo and the tests would otherwise compile pydrake's, scipy's and
# armstack's modules from source again (1-2 s each).
unexport PYTHONDONTWRITEBYTECODE
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.armstack-installed

.PHONY: demo test test-quick install browser bench lint readme crocoddyl-venv clean

# The packages install with uv (from the same registry as pip, resolved against
# the same pinned constraints.txt): it downloads and unpacks in parallel, 8 s where
# pip takes ~45 s on a fresh machine.  `pip install -c constraints.txt -e ".[dev]"`
# installs the same set.
UV_VERSION := 0.13.15
$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet "uv==$(UV_VERSION)"
	@# (setuptools warns at every editable install that a folder named like the package, armstack/,
	@# may take precedence on imports: that folder is the package, on purpose.)
	PYTHONWARNINGS="ignore:Editable installation" $(VENV)/bin/uv pip install --quiet --python $(PY) \
	  -c constraints.txt -e ".[dev]"
	touch $(STAMP)

# The numba kernels compile once, here, into numba's on-disk cache (models/ and
# stack/ __pycache__), so no solve pays for it; when cached this takes 0.2 s.
install: $(STAMP)
	$(PY) -m armstack.stack._warm

# Headless Chromium for the HTML replay tests (Debian package); the tests skip
# with a message saying why when it cannot be installed.
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
	      || echo "chromium could not be installed: browser tests will be skipped"; \
	  else echo "chromium missing and not root: browser tests will be skipped"; fi; }

# The demo compiles the kernels it runs (an iLQR solve's and the arm's step:
# about 25 s on two cores into a cold cache) rather than all of them (`make install`).
demo: $(STAMP)
	$(PY) -m armstack.stack._warm --only ilqr
	$(PY) scripts/demo.py
	$(PY) scripts/swingup.py

# One pytest-xdist worker per core; `--dist load` hands out tests as workers free
# up, the tests marked slow first (tests/conftest.py), and --durations lists the
# ten slowest at the end.  Plain `pytest` (one process) runs the same tests.
PYTEST_XDIST := -n auto --dist load

# The browser's download and install (about 30 s) runs beside the venv's install
# and the kernels' compilation (make -j2), not after them.
test:
	$(MAKE) --no-print-directory -j2 install browser
	$(PY) -m pytest $(PYTEST_XDIST) --durations=10

test-quick: install
	$(PY) -m pytest $(PYTEST_XDIST) -m "not slow"

bench: install
	$(PY) scripts/bench_models.py
	$(PY) scripts/bench_systems.py
	$(PY) scripts/bench_ilqr.py
	$(PY) scripts/bench_mpc.py

# Crocoddyl 3.2.1, the reference solver of scripts/bench_ilqr.py, needs exactly
# pin 4.0.0 (newer Pinocchio gives wrong answers silently): its own venv.  With
# mim-solvers 0.3.0, whose CSQP scripts/bench_csqp.py compares with (its module
# imports only after crocoddyl's: crocoddyl 3.2.1's wheel ships libcrocoddyl.so
# without a RUNPATH).
crocoddyl-venv:
	test -x .venv-crocoddyl/bin/python || $(PYTHON) -m venv .venv-crocoddyl
	.venv-crocoddyl/bin/pip install --quiet "crocoddyl==3.2.1" "pin==4.0.0" "libpinocchio==4.0.0" \
	  "example-robot-data-loaders==5.0.0" "mim-solvers==0.3.0" numpy

# Regenerate every table and figure of the README at the committed seeds and
# options (rerun after solver changes; tests/scripts/test_readme.py checks the
# README's tables against docs/*.json and the JSON against the scripts):
# the comparison tables and docs/compare.png, the balance paragraph and
# docs/balance.png, the robustness table and docs/robustness.png, the
# swing-up plot, the hold, reach and layered numbers the prose quotes
# (docs/hold_ur5.json, docs/reach_panda_mpc*.json, docs/layered_ur5.json), and the gallery's
# replay screenshots (headless Chromium,
# network off; `make browser` installs it).  A task that misses its goal
# stops the target with its exit status.
README_REPLAYS := out/readme
readme: install browser
	$(PY) scripts/compare.py --readme --no-progress
	$(PY) scripts/balance.py --readme --no-progress
	$(PY) scripts/robustness.py --readme --no-progress
	$(PY) scripts/swingup.py --no-progress --html $(README_REPLAYS)/swingup.html --json "" --plot docs/swingup_plot.png
	$(PY) scripts/reach.py --robot panda --controller mpc --html $(README_REPLAYS)/reach_panda_mpc.html \
	  --json docs/reach_panda_mpc.json --plot ""
	$(PY) scripts/reach.py --robot panda --controller mpc --offset 1.0 --html "" --json docs/reach_panda_mpc_offset1.json --plot ""
	$(PY) scripts/layered.py --html $(README_REPLAYS)/layered_ur5.html --json docs/layered_ur5.json --plot ""
	$(PY) scripts/hold.py --html "" --json docs/hold_ur5.json --plot ""
	$(PY) scripts/acrobot.py --no-progress --html "" --json docs/acrobot.json --plot docs/acrobot.png
	$(PY) scripts/avoid.py --html "" --json docs/avoid_ur5.json --plot docs/avoid_ur5.png
	$(PY) scripts/shelf.py --html $(README_REPLAYS)/shelf.html --json docs/shelf_panda.json --plot docs/shelf_panda.png
	$(PY) scripts/screenshot.py $(README_REPLAYS)/swingup.html docs/swingup.png \
	  $(README_REPLAYS)/reach_panda_mpc.html docs/reach_panda_mpc.png $(README_REPLAYS)/layered_ur5.html docs/layered_ur5.png
	rm -f docs/index.html docs/.index.lock  # the index of runs belongs with the runs in out/, not with the README's figures

lint: install
	$(PY) -m ruff check armstack models stack systems experiments scripts tests

clean:
	rm -rf out .pytest_cache

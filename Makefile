# swarmfly: the two commands of the README are `make demo` and `make test`.
# Both work on a fresh Debian/Ubuntu machine: they install the Debian packages the
# C++ core needs (apt-get when root, otherwise they print the command and stop),
# create a virtual environment, install the package with its test extras, and run.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
DEBIAN_PACKAGES := libeigen3-dev libceres-dev libgtest-dev libbenchmark-dev clang-format
# Warnings are errors in CI (CI=true is set there), plain warnings elsewhere.
WERROR := $(if $(filter true 1 yes,$(CI)),ON,OFF)
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
export CMAKE_BUILD_PARALLEL_LEVEL ?= $(JOBS)
CPP_BUILD := build/cpp
PYTEST_ARGS ?=
# The Python packages the README's commands install, at the versions last tested together
# (every package, dependencies included): a fresh machine gets the environment CI passed with,
# not whatever PyPI holds that day. To upgrade: `make test LOCK=` (the newest releases), then
# `make lock`, which rewrites the file from .venv.
LOCK_FILE := constraints.txt
LOCK ?= $(LOCK_FILE)
PIP_LOCK := $(if $(LOCK),-c $(LOCK))
CPP_SOURCES = $(wildcard cpp/include/swarmfly/*.hpp cpp/src/*.cpp bindings/*.hpp bindings/*.cpp tests/cpp/*.cpp benchmarks/cpp/*.cpp)

.PHONY: demo test deps venv install test-cpp test-py lint format stubs bench lock clean

demo: install
	$(PY) experiments/flagship.py

test: install lint test-cpp test-py

deps:
	@missing=""; for p in $(DEBIAN_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else \
	    echo "swarmfly needs Debian packages that are missing. Run:"; \
	    echo "  sudo apt-get update && sudo apt-get install -y$$missing"; \
	    exit 1; \
	  fi; \
	fi

$(VENV)/.created:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q $(PIP_LOCK) --upgrade pip
	$(PIP) install -q $(PIP_LOCK) "scikit-build-core>=0.10" "pybind11>=2.12" "cmake>=3.18" ninja setuptools wheel
	touch $@

venv: $(VENV)/.created

install: deps venv
	$(PIP) install -q $(PIP_LOCK) --no-build-isolation -Ccmake.define.SWARMFLY_WERROR=$(WERROR) -e ".[test,bench]"

test-cpp: deps venv
	$(VENV)/bin/cmake -S . -B $(CPP_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release \
	  -DSWARMFLY_BUILD_PYTHON=OFF -DSWARMFLY_BUILD_TESTS=ON -DSWARMFLY_BUILD_BENCHMARKS=ON \
	  -DSWARMFLY_WERROR=$(WERROR)
	$(VENV)/bin/cmake --build $(CPP_BUILD)
	cd $(CPP_BUILD) && $(CURDIR)/$(VENV)/bin/ctest --output-on-failure

test-py: install
	$(PY) -m pytest $(PYTEST_ARGS)

lint: install  # ruff, mypy and the stubs mypy reads come with the test extras
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	clang-format --dry-run --Werror $(CPP_SOURCES)

format: install
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .
	clang-format -i $(CPP_SOURCES)

# Regenerate the committed stubs from the built module (tests fail when they drift).
stubs: install
	$(PY) scripts/gen_stubs.py

# Rewrite the lock from the packages in .venv (after `make test` passed with them).
lock:
	@test -x $(PY) || { echo "no $(VENV): run make test first"; exit 1; }
	{ echo "# Written by \`make lock\` from a .venv that passed \`make test\` (see the Makefile's LOCK)."; \
	  $(PIP) freeze --all --exclude-editable; } > $(LOCK_FILE)

bench: install test-cpp
	$(CPP_BUILD)/bench_filters --benchmark_min_time=0.2
	$(CPP_BUILD)/bench_mrse --benchmark_min_time=0.2
	$(CPP_BUILD)/bench_stack --steps 5 --spread 0
	$(PY) benchmarks/bench_filters.py
	$(PY) benchmarks/bench_vasarhelyi.py
	$(PY) benchmarks/bench_sim.py --quick

clean:
	rm -rf build $(VENV)

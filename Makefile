# helmetcam: fresh-machine set-up and the two quick-start commands.
#   make demo   set up, then run the main job on the bundled sample (each brand on its own robot,
#               plain and force-controlled programs) -> out/demo/
#   make test   set up, then run the whole test suite
# Set-up: a .venv with the package (editable) and its dependencies, plus the Debian packages
# open3d needs to import (libusb-1.0-0) and, for the browser test, chromium; then one warm-up run
# of the sample compiles the numba kernels into helmetcam/*/__pycache__, so the first real run is warm.

SHELL  := /bin/bash
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.helmetcam-installed
SAMPLE := samples/demo_helmet.ply
DEMO   := out/demo

.PHONY: demo test setup system-deps browser-deps bench clean samples

demo: setup
	$(BIN)/helmetcam run $(SAMPLE) -o $(DEMO) --cell samples/cell.toml --robot all --post all --html $(DEMO)/preview.html
	$(BIN)/helmetcam post $(DEMO) --post all --force-n 30

test: setup browser-deps
	$(BIN)/python -m pytest -q tests

setup: system-deps $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || { \
	  echo "error: cannot create a virtual environment; install python3-venv (apt-get install -y python3-venv)"; exit 1; }
	@echo "installing helmetcam and its dependencies into $(VENV) (about a minute on a fresh machine)"
	@$(BIN)/python -m pip install -q --upgrade pip > $(VENV)/pip.log 2>&1 || true
	@$(BIN)/python -m pip install -q -e '.[test]' >> $(VENV)/pip.log 2>&1 || { \
	  grep -v '^WARNING: Location' $(VENV)/pip.log | tail -20; echo "error: pip install failed (log: $(VENV)/pip.log)"; exit 1; }
	@if [ -f samples/plugin_gcode/pyproject.toml ]; then \
	  $(BIN)/python -m pip install -q -e samples/plugin_gcode >> $(VENV)/pip.log 2>&1 || { \
	    echo "error: installing the sample plugin failed (log: $(VENV)/pip.log)"; exit 1; }; fi
	$(BIN)/python -c "import open3d, pinocchio, toppra, meshcat, trimesh, scipy, numba" || { \
	  echo "error: the installed packages do not import; see the messages above"; exit 1; }
	@echo "compiling the numba kernels (planner and robot) once, into their __pycache__ (30-60 s)"
	@$(BIN)/helmetcam run $(SAMPLE) -o $(VENV)/warmup --robot abb_irb2400 --post all --no-report -q \
	  || echo "warning: the warm-up run failed; the kernels compile at the first run instead"
	@rm -rf $(VENV)/warmup
	touch $(STAMP)

# open3d's import needs libusb-1.0 (a Debian package, not a wheel)
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0) >/dev/null; \
	  else \
	    echo "error: open3d needs the system library libusb-1.0; run: sudo apt-get install -y libusb-1.0-0"; exit 1; \
	  fi; \
	fi

# the browser test renders the preview page in headless Chromium; skipped (with the reason) without it
browser-deps:
	@if ! command -v chromium >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing chromium for the browser test"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1 \
	      || echo "warning: chromium could not be installed; the browser test will be skipped"; \
	  else \
	    echo "note: chromium is not installed and this user cannot install it; the browser test will be skipped"; \
	  fi; \
	fi

bench: setup
	$(BIN)/helmetcam bench all

# regenerate the bundled sample (deterministic)
samples: setup
	$(BIN)/helmetcam synth m1 --seed 7 -o $(SAMPLE)

clean:
	rm -rf out .pytest_cache

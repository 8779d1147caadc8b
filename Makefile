# Two commands on a fresh machine: `make demo` and `make test`.
VENV   ?= .venv
PYTHON ?= python3
BIN    := $(VENV)/bin
APT    := libportaudio2 espeak-ng mosquitto chromium chromium-driver graphviz tmux systemd
# mypy --strict covers the tests too: a helper typed wrong misleads every test using it.
TYPED  := interfaces robot_app behaviours skills perception world_model sim_backend tests

.PHONY: demo test test-fast bench lint typecheck clean system-deps

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# The core install: enough for the demo, the simulator and the service.
$(VENV)/.core: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e .
	touch $@

# Everything the tests exercise: torch (CNN classifier, learned baselines), sounddevice,
# pyroomacoustics, gymnasium, Dask distributed, pytest.
$(VENV)/.dev: pyproject.toml $(VENV)/.core
	$(BIN)/pip install -q -e ".[dev,torch,audio,acoustics,learned,distributed]"
	touch $@

# PortAudio for sounddevice, espeak-ng for spoken test audio, mosquitto (the MQTT
# broker the alert tests start), Chromium and its driver (the web view's browser
# test, through Selenium), Graphviz (`tree --render`) and tmux (the terminal
# view's test); best effort, tests that need them say so and skip when they
# cannot be installed.
system-deps:
	@missing=""; for p in $(APT); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing) >/dev/null 2>&1 \
	      || echo "note: could not install$$missing; the tests that need them will be skipped"; \
	  else echo "note: not root, not installing$$missing; the tests that need them will be skipped"; fi; \
	fi

demo: $(VENV)/.core
	$(BIN)/home-emergency demo

test: $(VENV)/.dev system-deps
	$(BIN)/lint-imports
	$(BIN)/mypy $(TYPED)
	$(BIN)/pytest -q

test-fast: $(VENV)/.dev
	$(BIN)/pytest -q -m "not slow"

bench: $(VENV)/.core
	$(BIN)/home-emergency bench --generate 1152 --seed 0 --agents ours,df,oracle,random --workers 2 --out out/bench

lint: $(VENV)/.dev
	$(BIN)/ruff check .
	$(BIN)/lint-imports

typecheck: $(VENV)/.dev
	$(BIN)/mypy $(TYPED)

clean:
	rm -rf $(VENV) out build *.egg-info

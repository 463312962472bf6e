# The two commands of the README. Each sets up .venv on first use: the demo with the runtime and test
# dependencies, the tests with the training extra too (torch, Ultralytics: about 1.5 min and 4.5 GB more), so that
# the training code (dataset builder, export, quantization, pruning) is tested wherever the suite runs, CI included.
PYTHON ?= python3.11
VENV ?= .venv
BIN = $(VENV)/bin

.PHONY: demo test clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

$(BIN)/.installed-train: pyproject.toml $(BIN)/.installed
	$(BIN)/python -m pip install --quiet -e '.[dev,train]'
	touch $@

# The main job: the shipped model on the shipped CARLA frames, one JSON line per frame, annotated frames saved.
demo: $(BIN)/.installed
	$(BIN)/tls-assist run examples/carla --save-vis runs/demo
	@echo "annotated frames: runs/demo/" >&2

# The closed-loop tests need MetaDrive; `tls-assist sim setup` installs it offline (a no-op when done). If it
# cannot (no EGL, no apt), tests/sim skip with the reason and the rest of the suite still runs.
test: $(BIN)/.installed-train
	$(BIN)/tls-assist sim setup || echo "tls-assist sim setup failed: the closed-loop tests will be skipped" >&2
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) runs .pytest_cache

# Two entry points for a fresh machine with Python >= 3.10: `make demo` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install lint test demo model-demo clean

$(BIN)/.installed: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $@

install: $(BIN)/.installed

lint: install
	$(BIN)/ruff check hipad_data tests benchmarks
	$(BIN)/mypy hipad_data
	$(BIN)/lint-imports --no-logo --no-cache  # the layer contract of DESIGN.md (pyproject.toml [tool.importlinter])

test: lint
	PATH="$(abspath $(BIN)):$$PATH" bash scripts/run-tests.sh

demo: install
	$(BIN)/hipad-data demo --out demo-out

model-demo: install  # synthesise, convert, gen-gt, anchors, train tiny on the CPU (~20 min), predict, score
	$(BIN)/hipad-model demo --out model-demo-out

clean:
	rm -rf $(VENV) demo-out model-demo-out .pytest_cache .mypy_cache .ruff_cache

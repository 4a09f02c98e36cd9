# lapgrasp: `make help` lists the targets.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
RUFF := $(BIN)/ruff check lapgrasp tests benchmarks

.DEFAULT_GOAL := help
.PHONY: help venv lock demo test lint bench viewer notebooks notebooks-html schema clean

help: ## List the targets
	@grep -hE '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  %-16s %s\n", $$1, $$2}'

# Every package of the dev venv, tools included, pinned for Python 3.10-3.13 on every OS (uv's universal
# resolution); `make lock` updates it on purpose. pyproject.toml keeps ranges for `pip install lapgrasp`.
LOCK := requirements.lock
UV_VERSION := 0.13.15

$(STAMP): pyproject.toml $(LOCK)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

venv: $(STAMP) ## Create .venv/ and install the locked packages and lapgrasp into it (done on demand by the others)

lock: ## Update requirements.lock to the newest releases that pyproject.toml's ranges allow
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet uv==$(UV_VERSION)
	printf 'hatchling\neditables\n' | $(BIN)/uv pip compile pyproject.toml - --extra dev --universal --python-version 3.10 \
		--upgrade --quiet --custom-compile-command 'make lock' -o $(LOCK)

demo: $(STAMP) ## Run the main job on built-in defaults
	$(BIN)/lapgrasp demo --out out

# mypy runs on the second core while pytest runs (its output is printed after the tests); either failing fails
test: $(STAMP) ## Lint (ruff, then mypy --strict alongside the tests), and run the whole test suite
	$(RUFF)
	@mkdir -p .mypy_cache; ($(BIN)/mypy > .mypy_cache/make-test.log 2>&1; echo $$? > .mypy_cache/make-test.rc) & \
	$(BIN)/python -m pytest -n auto --dist loadfile --durations=20; rc=$$?; wait; echo "mypy --strict:"; cat .mypy_cache/make-test.log; \
	test "$$(cat .mypy_cache/make-test.rc)" = 0 && exit $$rc || exit 1

lint: $(STAMP) ## Lint with ruff, then type-check the package with mypy --strict
	$(RUFF)
	$(BIN)/mypy

viewer: $(STAMP) ## Serve the Meshcat viewer on 127.0.0.1 and print its URL
	$(BIN)/lapgrasp viewer

notebooks: $(STAMP) ## Install JupyterLab into .venv/ and open the notebooks
	$(BIN)/python -m pip install --quiet -e '.[notebooks]'
	cd notebooks && ../$(BIN)/jupyter lab

schema: $(STAMP) ## Write docs/schema.md and the scenario and study JSON Schemas from the declared keys
	$(BIN)/python -c "from lapgrasp.schema_docs import reference_document; print(reference_document(), end='')" > docs/schema.md
	$(BIN)/python -c "import json; from lapgrasp.scenarios import json_schema; print(json.dumps(json_schema(), indent=1))" > docs/scenario.schema.json
	$(BIN)/python -c "import json; from lapgrasp.studies import json_schema; print(json.dumps(json_schema(), indent=1))" > docs/study.schema.json

notebooks-html: $(STAMP) ## Execute every notebook into out/notebooks/ as HTML, with an index.html
	$(BIN)/python -m pip install --quiet -e '.[notebooks]'
	mkdir -p out/notebooks
	LAPGRASP_NOTEBOOK_OUT=$(CURDIR)/out/notebooks $(BIN)/jupyter nbconvert --to html --execute \
		--ExecutePreprocessor.timeout=600 --output-dir out/notebooks notebooks/*.ipynb
	$(BIN)/python notebooks/make_index.py out/notebooks

bench: $(STAMP) ## Run the benchmarks and print their tables
	$(BIN)/python benchmarks/run.py
	$(BIN)/python benchmarks/tune_latency.py

clean: ## Remove the virtual environment, caches and generated output
	rm -rf $(VENV) out .pytest_cache .ruff_cache .mypy_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

# lapgrasp: `make help` lists the targets.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.DEFAULT_GOAL := help
.PHONY: help venv demo test lint bench viewer notebooks notebooks-html schema clean

help: ## List the targets
	@grep -hE '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  %-16s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP) ## Create .venv/ and install lapgrasp into it (done on demand by the others)

demo: $(STAMP) ## Run the main job on built-in defaults
	$(BIN)/lapgrasp demo --out out

test: $(STAMP) lint ## Lint, then run the whole test suite
	$(BIN)/python -m pytest

lint: $(STAMP) ## Lint with ruff
	$(BIN)/ruff check lapgrasp tests benchmarks

viewer: $(STAMP) ## Serve the Meshcat viewer on 127.0.0.1 and print its URL
	$(BIN)/lapgrasp viewer

notebooks: $(STAMP) ## Install JupyterLab into .venv/ and open the notebooks
	$(BIN)/python -m pip install --quiet -e '.[notebooks]'
	cd notebooks && ../$(BIN)/jupyter lab

schema: $(STAMP) ## Write docs/schema.md and the scenario and study JSON Schemas from the declared keys
	$(BIN)/python -c "from lapgrasp.schema import reference_document; print(reference_document(), end='')" > docs/schema.md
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
	rm -rf $(VENV) out .pytest_cache .ruff_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

# make test       -- bootstrap .venv on first use, then run the test suite
# make reproduce  -- bootstrap .venv on first use, then regenerate every result and report and
#                   verify them against the committed ones (dppt verify); EXACT=0 for the
#                   faster native compute (docs/replication.md)
# make docs       -- bootstrap .venv on first use, then build the documentation site into site/
#                   (mkdocs-material, --strict: a broken link or anchor fails the build)
# make clean-notebooks -- strip outputs from notebooks/*.ipynb (the nbstripout git filter that
#                         the bootstrap registers does the same on git add)
# The bootstrap installs the optional extras too: the sb3-contrib peer rows of Table I (peers)
# and the Ray backend, which the tests compare with the local one (ray).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl
# trials in parallel, one per core (results do not depend on it: docs/design.md §10)
JOBS ?= $(shell nproc 2>/dev/null || echo 1)
# pytest-xdist workers of make test (tests/conftest.py groups the tests; docs/design.md §10)
TEST_WORKERS ?= 2

# nbstripout keeps notebooks/*.ipynb in git without outputs (.gitattributes: filter=nbstripout).
# Besides its defaults (outputs, execution counts, metadata.widgets, cell execution/collapsed/
# scrolled metadata) it strips these, so a notebook saved by Jupyter equals the committed form.
NB_EXTRA_KEYS := metadata.language_info.codemirror_mode metadata.language_info.file_extension \
	metadata.language_info.mimetype metadata.language_info.nbconvert_exporter \
	metadata.language_info.pygments_lexer metadata.language_info.version

.PHONY: test reproduce docs lint bench clean-venv clean-notebooks nbstripout-filter

$(BIN)/dppt: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,peers,ray]'
	$(MAKE) --no-print-directory nbstripout-filter
	touch $(BIN)/dppt

# register the nbstripout git filter in this clone (idempotent; nothing outside a git checkout)
nbstripout-filter:
	if [ "$$(git rev-parse --show-toplevel 2>/dev/null)" = "$$(pwd -P)" ]; then \
	  $(BIN)/nbstripout --install --attributes .gitattributes && \
	  git config filter.nbstripout.extrakeys '$(NB_EXTRA_KEYS)'; fi

# strip outputs and Jupyter's metadata from the notebooks in place (what the filter commits)
clean-notebooks: $(BIN)/dppt
	$(BIN)/nbstripout --extra-keys '$(NB_EXTRA_KEYS)' notebooks/*.ipynb

test: $(BIN)/dppt
	$(BIN)/ruff check dppt tests
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup

# EXACT=1 (default) computes in the reference's class (float32, every library capped to AVX2:
# the committed results byte for byte on any x86-64 CPU with AVX2); EXACT=0 computes natively
# (bf16 where the CPU has it, the widest instruction sets: faster, another draw of each model)
EXACT ?= 1
COMPUTE := $(if $(filter 0,$(EXACT)),native,reference)

# then compares the rewritten results/ with those committed at HEAD (dppt verify: writes
# results/verification.json; make fails where they disagree, beyond the intervals and the
# spread of the model draws, not where they are another draw: docs/replication.md)
reproduce: $(BIN)/dppt
	$(BIN)/dppt reproduce --profile paper --jobs $(JOBS) --compute $(COMPUTE)
	$(BIN)/dppt verify

# the pages of docs/ (mkdocs.yml), with results/ and reports/ served beside them
docs: $(BIN)/dppt
	$(BIN)/mkdocs build --strict --site-dir site

bench: $(BIN)/dppt
	$(BIN)/dppt bench --out results/bench.json

lint: $(BIN)/dppt
	$(BIN)/ruff check dppt tests

clean-venv:
	rm -rf $(VENV)

# The two commands a newcomer needs (see README): `make demo` and `make test`.
PY ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
export HF_HUB_OFFLINE := 1

.PHONY: install demo test tools bench checkpoint

$(BIN)/p3dtrack: pyproject.toml requirements/no-deps.txt
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -e '.[dev,bench,learned]'
	$(BIN)/pip install -q --no-deps -r requirements/no-deps.txt
	touch $@

install: $(BIN)/p3dtrack

# Test tools from Debian: headless Chromium for the web-page tests (never a test tool's own browser
# download) and the standalone docker-compose that checks docker-compose.yml without a Docker engine.
tools:
	@command -v chromium >/dev/null && command -v docker-compose >/dev/null || { apt-get update -qq && \
	  apt-get install -y -qq --no-install-recommends chromium docker-compose; }

demo: install
	$(BIN)/p3dtrack demo

test: install tools
	$(BIN)/python -m pytest -q

# The benchmarks' checkpoint is brought to the current recipe first: a finished one is only evaluated
# again (about a minute), one an older recipe made (fewer clips, other training settings) is trained again.
bench: install
	$(MAKE) checkpoint LABELS=sfm
	$(BIN)/python bench/run_all.py

# The trained checkpoint of the benchmarks: the `small` network on generated kitti-like clips, with
# its held-out metrics (checkpoints/kitti-like/metrics.json), the baseline network trained beside it in a
# second process. About two hours on 2 CPU cores; interrupted runs continue. LABELS=truth trains it on the
# true 3D centres instead (Table 4: labels without SfM's errors).
LABELS ?= sfm
CHECKPOINT_DIR := checkpoints/kitti-like$(if $(filter truth,$(LABELS)),-truth,)
checkpoint: install
	$(BIN)/python -m model.train.synthetic --out $(CHECKPOINT_DIR) --labels $(LABELS) --jobs 2

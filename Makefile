# safemap-geo: every target that needs the environment depends on `install`, so each works on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TORCH_PIN := torch==2.13.0
IMAGECORRUPTIONS_PIN := imagecorruptions==1.1.2
JOBS ?= 2
# test worker processes (one torch thread each; files are spread over them whole)
TEST_JOBS ?= 2

.PHONY: install demo study test test-fast bench lint clean

install: $(STAMP)

$(STAMP): pyproject.toml setup.py
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# The pinned CPU build that lies on this disk goes in first, so no CUDA wheel is ever resolved.
	$(BIN)/pip install --quiet $(TORCH_PIN)
	# the optional extras the tests exercise (real-data readers, ONNX export, cluster launchers and sweepers,
	# TensorBoard)
	# compat editable mode: src/ on sys.path, so Hydra discovers the package's plugin (hydra_plugins/) that
	# registers the code's config defaults
	$(BIN)/pip install --quiet -e '.[dev,av2,export,cluster,tracking]' --config-settings editable_mode=compat
	# the corruption parity tests' reference, without its opencv-python requirement (the project's OpenCV gives cv2)
	$(BIN)/pip install --quiet --no-deps $(IMAGECORRUPTIONS_PIN)
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

demo: install
	$(BIN)/python -m safemap_geo.cli.demo

# the seeded SafeMap study of conf/study/robust.yaml (reference baseline, maskaug / safemap-image / safemap-ray x
# seeds, ablations):
# about 1.5 h on 2 cores with two one-thread jobs; results in runs/robust/report.md
study: install
	$(BIN)/python -m safemap_geo.cli.study --jobs $(JOBS)

# the full suite (what CI runs), with the 15 slowest tests listed
test: install
	OMP_NUM_THREADS=$${OMP_NUM_THREADS:-1} $(BIN)/python -m pytest -q -n $(TEST_JOBS) --dist loadfile --durations=15

# the suite without the tests marked slow (training runs, notebooks, CLI end to end)
test-fast: install
	OMP_NUM_THREADS=$${OMP_NUM_THREADS:-1} $(BIN)/python -m pytest -q -n $(TEST_JOBS) --dist loadfile -m "not slow" \
		--durations=15

bench: install
	$(BIN)/python benchmarks/run_all.py

lint: install
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

clean:
	rm -rf runs outputs multirun lightning_logs .pytest_cache

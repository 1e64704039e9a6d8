# Two entry points that work on a fresh clone with Python 3.11, make and apt:
#   make demo   set up .venv and run the main job on the bundled frames (writes demo_out/)
#   make test   set up .venv and run the test suite
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: demo test lint bench mutants mutants-recheck clean

$(STAMP): pyproject.toml
	@# open3d needs Debian's libusb-1.0-0 at import time.
	@ldconfig -p | grep -q 'libusb-1.0.so.0' || \
		($(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq libusb-1.0-0)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	@# torch first, pinned: a looser requirement with no torch installed pulls a CUDA build.
	$(BIN)/python -m pip install -q torch==2.13.0
	@# openvino: the second runtime engine, so its parity and engine-choice tests run in CI.
	$(BIN)/python -m pip install -q -e ".[train,data,robot,cluster,annotate,openvino,tune,dev]"
	touch $(STAMP)

demo: $(STAMP)
	rm -rf demo_out
	$(BIN)/edgeseg encode tests/data/mosd/test0.pcd tests/data/mosd/test31.pcd \
		--profile mosd --out demo_out/mosd
	$(BIN)/edgeseg encode tests/data/esanet/sample_depth.png --rgb tests/data/esanet/sample_rgb.png \
		--intrinsics 365.5,365.5,255.5,211.5 --depth-scale 0.0001 --max-valid-raw 65534 \
		--profile esanet --out demo_out/esanet
	@# The bundled default model (edgeseg/pretrained/MODEL_CARD.md) on six synthetic frames.
	$(BIN)/edgeseg eval --model edgeseg/pretrained/edge_rgbh_crf.onnx --data tests/data/warehouse \
		--split test --out demo_out/segment --overlays 6 --no-progress
	@# The edge runtime (CRF as a stage, objects with 3D distances) on the same frames.
	$(BIN)/edgeseg segment tests/data/warehouse --split test --out demo_out/runtime --objects
	@echo "demo: encodings in demo_out/{mosd,esanet}/ (previews, encode.md timings);" \
		"segmentation overlays and report in demo_out/segment/ (metrics.md, overlays/);" \
		"runtime labels, clouds, objects, timings in demo_out/runtime/ (segment.md)"

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check edgeseg export compress tests

bench: $(STAMP)
	$(BIN)/edgeseg encode --benchmark --out bench_out --overwrite
	@# Compression: the default model's variants fine-tuned, measured in one interleaved pass,
	@# the goals asserted as ratios of that run (bench_out/compression/: manifest.md, pareto.png).
	$(BIN)/python -m pip install -q -e ".[openvino]"
	$(BIN)/python -m pytest -q -m perf tests/test_perf_compression.py

# Mutation testing with cosmic-ray (not CI: about an hour niced on 2 cores); the sets, their
# scope and the survivors are in docs/testing.md. One set: make mutants MUTANT_SETS=compress
MUTANT_SETS ?=
mutants: $(STAMP)
	$(BIN)/python -m pip install -q -e ".[mutants]"
	nice -n 19 $(BIN)/python mutants/run.py $(MUTANT_SETS)
	@# The deliberate break of each cause issue 25 named, and the test that must catch it.
	nice -n 19 $(BIN)/python mutants/causes.py

# The survivors of the last `make mutants` against today's tests (after tests were added):
# KILLED / EQUIVALENT (mutants/equivalent/SET.toml) / SURVIVED / GONE per survivor.
mutants-recheck: $(STAMP)
	nice -n 19 $(BIN)/python mutants/recheck.py $(or $(MUTANT_SETS),$(basename $(notdir $(wildcard mutants/out/*.sqlite))))

clean:
	rm -rf $(VENV) demo_out bench_out build dist *.egg-info mutants/out

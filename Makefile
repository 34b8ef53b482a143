# Two commands do all the set-up on a fresh machine with only Python:
#   make demo   creates .venv, installs tusk with every extra, runs `tusk demo`
#   make test   creates .venv, installs tusk with every extra and the test tools, runs the tests
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.tusk-installed
OUT    ?= tusk-demo

.PHONY: install test test-fast demo bench study clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[all,dev]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

demo: $(STAMP)
	$(BIN)/tusk demo --out $(OUT)

# Benchmarks (figures in README.md): each script writes JSON under bench-out/. One BLAS thread:
# these are small problems, and BLAS worker threads only add contention on two cores.
BENCH := OPENBLAS_NUM_THREADS=1 $(BIN)/python
bench: $(STAMP)
	mkdir -p bench-out
	$(BENCH) benchmarks/bench_tunnel.py --json bench-out/tunnel.json
	$(BENCH) benchmarks/bench_allocation.py --json bench-out/allocation.json
	$(BENCH) benchmarks/bench_calibration.py --json bench-out/calibration.json
	$(BENCH) benchmarks/bench_learning.py --campaign paper --json bench-out/learning.json
	$(BENCH) benchmarks/bench_tracking.py --json bench-out/tracking.json
	$(BENCH) benchmarks/bench_io.py --json bench-out/io.json
	$(BENCH) benchmarks/bench_onnx.py --json bench-out/onnx.json
	$(BENCH) benchmarks/bench_box.py --json bench-out/box.json
	$(BENCH) benchmarks/bench_mpc.py --json bench-out/mpc.json
	$(BENCH) benchmarks/bench_allocator_tick.py --json bench-out/allocator_tick.json
	$(BENCH) benchmarks/fuzz_protocol.py --json bench-out/fuzz_protocol.json

# The long studies behind README's accuracy tables (tens of minutes each on two cores).
study: $(STAMP)
	mkdir -p bench-out
	$(BENCH) benchmarks/pcf_accuracy.py --jobs 2 --paper-inputs --json bench-out/pcf_accuracy.json
	$(BENCH) benchmarks/paper_comparison.py --seeds 0 1 2 --jobs 2 --out bench-out/paper_comparison
	$(BENCH) benchmarks/diagnose_study.py --plant independent --jobs 2 --out bench-out/diagnose_independent
	$(BENCH) benchmarks/diagnose_study.py --plant tunnel --strengths 1,3 --seeds 0,1 --clean-seeds 0,1,2,3 --jobs 2 --out bench-out/diagnose_tunnel
	$(BENCH) benchmarks/diagnose_study.py --plant tunnel --schedules full --strengths 1 --seeds 0 --clean-seeds 0,1 --jobs 2 --out bench-out/diagnose_tunnel_full
	$(BENCH) benchmarks/box_exactness.py --problems 100000 --json bench-out/box_exactness.json
	$(BENCH) benchmarks/mpc_study.py --diagnose --json bench-out/mpc_study.json
	$(BENCH) benchmarks/bench_scale.py --json bench-out/scale.json

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache

# twist-fmi: the two fresh-machine commands are `make cosim` and `make test`.
# Each creates .venv and installs the project into it first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.twist-fmi-installed

.PHONY: all venv fmus dist cosim report test test-under-load bench fuzz clean

all: fmus

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# Incremental: twist-fmi build hashes its inputs and does nothing when they are unchanged.
fmus: $(STAMP)
	$(BIN)/twist-fmi build

# Every model, FMI 2 and 3, with binaries for Windows, Linux and macOS (x86_64 and ARM): build/dist/fmi{2,3}/
# and build/dist/SHA256SUMS. Cross-compiled with zig (the dist extra); the platform list is twist_fmi/build/platforms.py.
dist: $(STAMP)
	$(BIN)/twist-fmi build --platforms all

cosim: fmus
	$(BIN)/twist-fmi cosim examples/paper.toml --out build/cosim

# The sampling-rate robustness report: build/report/index.html, points.csv, summary.json.
# Then its first screen as a picture (build/report/first-screen.png, the README's), where Chromium is.
report: fmus
	$(BIN)/twist-fmi report examples/report.toml --out build/report --refine
	$(BIN)/python -m twist_fmi.studies.screenshot --optional build/report/index.html build/report/first-screen.png

test: fmus
	$(BIN)/python -m pytest

# `make test` 3 times in a row while 4 busy processes keep both cores busy; every run must pass (issue 24).
# RUNS=n and HOGS=n change the counts. CI runs the plain `make test`.
test-under-load: fmus
	bash .ci/under-load

# bench_engines: the compiled stepper vs the Python loop, libcosim and a pure C master (issue 10)
# bench_long_runs: the whole cosim command against the stepping alone, 2e6 and 2e7 steps a run (issue 23)
bench: fmus
	$(BIN)/python benchmarks/bench_engines.py
	$(BIN)/python benchmarks/bench_step_loop.py
	$(BIN)/python benchmarks/bench_mcap_log.py
	$(BIN)/python benchmarks/bench_memory.py
	$(BIN)/python benchmarks/bench_workers.py
	$(BIN)/python benchmarks/bench_long_runs.py

# libFuzzer + ASan + UBSan on every FMU (FMI 2 and 3) and the compiled stepper, FUZZ_SECONDS in all,
# then llvm-cov line coverage.
# The corpus in fmu_src/fuzz/corpus grows and is minimized: commit it. See fmu_src/fuzz/fuzz.py.
FUZZ_SECONDS ?= 600
fuzz: $(STAMP)
	@command -v clang >/dev/null && command -v llvm-cov >/dev/null && command -v llvm-profdata >/dev/null || \
	  { echo "make fuzz needs clang with libFuzzer and llvm-cov: apt-get install clang libclang-rt-14-dev llvm"; exit 2; }
	$(BIN)/python fmu_src/fuzz/fuzz.py run --seconds $(FUZZ_SECONDS)

clean:
	rm -rf build

# The two set-up commands of the README: `make demo` and `make test`.
# Both create the virtual environment (.venv) and install sumo-pf with SUMO from PyPI first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test perf venv clean

$(BIN)/sumo-pf: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,dask]'
	touch $@

venv: $(BIN)/sumo-pf

# The main job on the bundled real sample (NGSIM I-80): estimate each target driver with the
# particle filter on 3 s of history, predict 5 s in SUMO, and compare with constant speed.
DEMO_RUN := --targets 10 --history 3 --horizon 5 --seed 1 --force
demo: venv
	@echo "sumo-pf demo: the same 10 drivers of the bundled NGSIM I-80 sample (scenarios/i80-sample),"
	@echo "  predicted for 5 s in SUMO after 3 s of history, by two models:"
	@echo "  idm-pf (each driver's IDM estimated online by the particle filter) and const-speed (the baseline)."
	@echo "  Each run prints its RMSE against the recording 1..5 s after t0; then both are compared."
	@echo
	$(BIN)/sumo-pf run --model idm-pf $(DEMO_RUN) --out runs/demo-idm-pf
	@echo
	$(BIN)/sumo-pf run --model const-speed $(DEMO_RUN) --out runs/demo-const-speed
	@echo
	$(BIN)/sumo-pf compare runs/demo-idm-pf runs/demo-const-speed --out runs/demo-compare --force
	@echo
	@echo "Figures: runs/demo-compare/compare.png (both models' RMSE on one plot; table in compare.md);"
	@echo "  per run: runs/demo-<model>/rmse.png, events.png; SUMO's fcd.xml and trajectories.parquet beside them."

test: venv
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2

# Performance (not the paper's experiment, which is `sumo-pf bench`): the filter's
# particle-updates per second and the closed loop's cost per step.
perf: venv
	$(BIN)/python tools/perf_filter.py
	$(BIN)/python tools/perf_cosim.py

clean:
	rm -rf $(VENV) runs .pytest_cache

# The two commands a new user needs: `make demo` and `make test`. Both bootstrap .venv from the pins.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint venv clean

$(STAMP): requirements.txt requirements-dev.txt pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --disable-pip-version-check -r requirements-dev.txt
	$(BIN)/pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

# The main job on the shipped sample log. A FAIL verdict (exit 2) is a result, not a broken demo: the
# report says why; any other non-zero exit is an error.
demo: $(STAMP)
	$(BIN)/calib run sample_logs/synthetic_drive.mcap --out calib_out/demo; \
	rc=$$?; if [ $$rc -eq 2 ]; then echo "demo: verdict FAIL, see calib_out/demo/report.md"; exit 0; fi; exit $$rc
	@echo "demo: outputs in calib_out/demo (report.md, calibration.yaml, run.rrd; open it with: calib view calib_out/demo)"

test: $(STAMP)
	$(BIN)/python -m pytest tests

lint: $(STAMP)
	$(BIN)/ruff check calib tests tools

clean:
	rm -rf $(VENV) calib_out .pytest_cache

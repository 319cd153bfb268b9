# The two commands of the README. Each sets up what it needs (tools/setup.sh).
.PHONY: demo test test-fast bench lint lock clean

VENV := .venv
PY := $(VENV)/bin/python

demo:
	@bash tools/setup.sh
	$(VENV)/bin/workbench demo --data data/sample --out out/demo

test:
	@bash tools/setup.sh --with-pcl --with-browser
	$(PY) -m pytest -q -n 2 --dist loadfile

test-fast:  # the suite without the slow end-to-end cases (KITTI refines, notebooks, browser)
	@bash tools/setup.sh --with-pcl
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not slow"

bench:
	@bash tools/setup.sh --with-pcl
	$(VENV)/bin/workbench bench lidar

lint:
	@bash tools/setup.sh
	$(VENV)/bin/ruff check src tests

lock:
	@bash tools/setup.sh
	$(PY) -m pip freeze --exclude-editable | grep -v '^workbench' > requirements.lock.new
	mv requirements.lock.new requirements.lock

clean:
	rm -rf $(VENV) out

# casescan: the two commands are `make demo` and `make test`; both bootstrap on first use.
SHELL := /bin/bash
.DEFAULT_GOAL := help
ROOT := $(CURDIR)

.PHONY: help build demo test lint bench clean distclean

help:
	@echo "make demo   run a whole simulated scan session of the paper's casing, recorded, with its report"
	@echo "make test   run every test (unit, interfaces, nodes, system) and lint"
	@echo "make build  bootstrap the venv and colcon build the workspace (both targets above do it)"
	@echo "make bench  run the benchmark suite"
	@echo "make lint   flake8 + docstring lint of all Python code"

build:
	@tools/bootstrap.sh

demo: build
	@source setup.sh && tools/demo.sh

test: build
	@source setup.sh && tools/run_tests.sh

lint: build
	@source setup.sh && tools/run_tests.sh --lint-only

bench: build
	@source setup.sh && python bench/run_all.py

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log

distclean: clean
	rm -rf .venv

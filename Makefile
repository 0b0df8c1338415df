# delta_control - the two commands a newcomer needs:  make demo   and   make test
SHELL := /bin/bash
PY ?= python3.11
VENV := .venv
VPY := $(VENV)/bin/python
# DDS stays on this machine; each target gets its own domain so parallel runs do not cross-talk.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONUNBUFFERED := 1

.PHONY: venv test bench demo validate soak clean

$(VENV)/.stamp: requirements.txt requirements-ros.txt requirements-base.txt interfaces/requirements.txt $(wildcard interfaces/*/*.msg interfaces/*/*/*.msg interfaces/*/*/*.action interfaces/*/*/*.srv interfaces/*/CMakeLists.txt interfaces/*.cmake)
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	$(VPY) -m pip install -q -e . --no-deps
	$(VPY) interfaces/build.py    # control_msgs (subset) and tf2_msgs where they do not import
	$(VPY) -m delta_control.model.compiled    # numba compiles the model into its cache now, not at the first start
	$(VPY) -m delta_control.control.pid       # and the PID's tick
	$(VPY) -m delta_control.closed_loop.steady    # and the steady period (the composed loop's)
	touch $@

venv: $(VENV)/.stamp

# the real launch / launch_ros for the launch tests (../shared/vendor; none of the package needs them)
$(VENV)/.launch-stamp: $(VENV)/.stamp interfaces/vendor_launch.py interfaces/composition_interfaces/CMakeLists.txt
	$(VPY) interfaces/vendor_launch.py
	touch $@

test: venv $(VENV)/.launch-stamp
	ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-61} $(VPY) -m pytest -q test

bench: venv
	ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-62} $(VPY) -m bench

soak: venv
	ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-64} $(VPY) -m bench.soak $(or $(MINUTES),10)

validate: venv
	$(VPY) -m delta_control.tools.cli validate --out out

demo: venv
	ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-63} $(VPY) -m delta_control.tools.cli demo --out out $(if $(MODE),--mode $(MODE),) $(if $(LINK),--servo-link $(LINK),)

clean:
	rm -rf build install log out .pytest_cache

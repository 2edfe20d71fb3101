# Quadrotor teleoperation with input delay — the two commands a fresh machine needs:
#   make run    set up .venv if missing, start slave + master, print the page URL
#   make train  the same page and pilots with the virtual drone alone (no slave)
#   make test   set up .venv if missing, run the test suite
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
CONFIG  ?= configs/default.toml
ARGS    ?=

.PHONY: setup test run train bench figures envelope compensation lint chromium netem-check clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

test: $(STAMP)
	SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy $(VPY) -m pytest

lint: $(STAMP)
	$(VPY) -m ruff check .

# Slave and master together; joystick if one is connected, otherwise the scripted pilot.
# --realtime: SCHED_FIFO for the master loop when permitted (else normal priority, said so).
run: $(STAMP)
	$(VPY) -m master --config $(CONFIG) --spawn-slave --pilot auto --realtime --record build/run.mcap $(ARGS)

# Training mode: the virtual drone alone (same page and pilots, no slave, no link).
train: $(STAMP)
	$(VPY) -m master --config $(CONFIG) --training --pilot auto --realtime --record build/train.mcap $(ARGS)

# Long measurements, not part of `make test`.
bench: $(STAMP)
	$(VPY) -m pip install --quiet -e '.[bench]' || echo "bench extra (rotorpy) not installable: comparison row skipped"
	$(VPY) -m common.sim.bench --out build/bench.json

figures: $(STAMP)
	$(VPY) -m common.sim.experiments --out figures

# Live delay margin (SPEC 8.2): the square over constant delays, each control configuration
# (real processes and relay; ~7 min, 19 flights). Table and figure in build/compensation.{json,png}.
compensation: $(STAMP)
	flock /tmp/quadtele-flight.lock $(VPY) -m master.compensation --out build/compensation.json $(ARGS)

# Offline flight-envelope sweep (issue 9): 1000 seeded beginner pilots x delays 0 / 250 ms.
envelope: $(STAMP)
	$(VPY) -m common.sim.envelope --pilots 1000 --out build/envelope.json --fig figures/envelope.png

# Debian chromium for the headless browser tests (never `playwright install`).
chromium:
	@test -x /usr/bin/chromium || (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium)

netem-check: $(STAMP)
	$(VPY) -m common.netlab.netem check

clean:
	rm -rf build .pytest_cache .ruff_cache

# The two commands of the README: `make demo` and `make test`. Each does all the set-up first.
BUILD   ?= build
JOBS    ?= $(shell nproc)
WERROR  ?= OFF
CMAKE_FLAGS ?=

DEPS := cmake ninja-build g++ pkg-config libboost1.81-dev libeigen3-dev nlohmann-json3-dev libspdlog-dev \
        libgtest-dev libgmock-dev libbenchmark-dev libsqlite3-dev libsystemd-dev libmodbus-dev gnuplot-nox

SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: all deps configure build test demo bench plots clean

all: build

# Installs only what is missing; silent when everything is there.
deps:
	@missing=""; for p in $(DEPS); do \
	  dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q '^install ok installed$$' || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "make deps: installing$$missing"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing >/dev/null; \
	fi

$(BUILD)/build.ninja: | deps
	cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release -DHBEAM_WERROR=$(WERROR) $(CMAKE_FLAGS)

configure: $(BUILD)/build.ninja

build: deps configure
	cmake --build $(BUILD) -j $(JOBS)

test: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS) --timeout 300

# hbeamd with its emulated stations, one 8-plate job run by hbeamctl, its result, a clean SIGTERM.
demo: build
	scripts/demo.sh $(BUILD)

bench: build
	$(BUILD)/bin/hbeam-bench-sim

# Training curves (docs/*.png) from the shipped models' CSV logs.
plots: deps
	gnuplot docs/plots/training.gp

clean:
	rm -rf $(BUILD)

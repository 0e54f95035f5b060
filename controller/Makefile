# The YRC1000 controller's portable core, its unit tests and its fuzz harness (Linux, gcc or
# clang). `make test` builds everything with -Werror under AddressSanitizer and
# UndefinedBehaviorSanitizer and runs the unit tests and 200 000 fuzz inputs.
CC ?= cc
BUILD ?= build
WARN = -std=c99 -pedantic -Wall -Wextra -Werror -Wshadow -Wstrict-prototypes -Wmissing-prototypes \
       -Wpointer-arith -Wcast-qual -Wwrite-strings -Wvla
SAN = -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
CFLAGS ?= -O1 -g
ALL_CFLAGS = $(WARN) $(CFLAGS) -Iinclude
CORE = src/crc32.c src/sha256.c src/protocol.c src/core.c src/units.c
HEADERS = $(wildcard include/peg/*.h) tests/check.h
FUZZ_INPUTS ?= 200000

# The controller on Linux with the MuJoCo model as its robot (peg-robot-emulator backend=c):
#   make sim MUJOCO_DIR=$(python -c "import mujoco, os; print(os.path.dirname(mujoco.__file__))")
MUJOCO_DIR ?=
MUJOCO_LIB ?= $(firstword $(wildcard $(MUJOCO_DIR)/libmujoco.so.*))
SIM_WATCHDOG_MAX ?= 100

.PHONY: all test sim motoplus-sim harness motoplus-check fuzz-long clean
all: $(BUILD)/unit $(BUILD)/fuzz $(BUILD)/libpegcore.a

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/unit: $(CORE) tests/unit.c $(HEADERS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) $(SAN) -o $@ $(CORE) tests/unit.c -lm

$(BUILD)/fuzz: $(CORE) tests/fuzz_parser.c $(HEADERS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) $(SAN) -o $@ $(CORE) tests/fuzz_parser.c -lm

# the core without sanitizers, for the platform layers
$(BUILD)/libpegcore.a: $(CORE) $(HEADERS) | $(BUILD)
	rm -f $@
	for f in $(CORE); do $(CC) $(ALL_CFLAGS) -O2 -c $$f -o $(BUILD)/$$(basename $$f .c).o || exit 1; done
	ar rcs $@ $(patsubst src/%.c,$(BUILD)/%.o,$(CORE))

sim: $(BUILD)/peg-controller-sim

$(BUILD)/peg-controller-sim: $(CORE) linux/sim_controller.c linux/sim_robot.c linux/sim_robot.h linux/sim_cell.c linux/sim_cell.h $(HEADERS) | $(BUILD)
	@test -n "$(MUJOCO_LIB)" || { echo "set MUJOCO_DIR to the mujoco package (libmujoco.so.*, include/)"; exit 2; }
	$(CC) $(WARN) $(CFLAGS) -O2 -Iinclude -isystem $(MUJOCO_DIR)/include -DPEG_MAX_WATCHDOG_PERIODS=$(SIM_WATCHDOG_MAX)u \
	    -o $@ $(CORE) linux/sim_controller.c linux/sim_robot.c linux/sim_cell.c $(MUJOCO_LIB) -Wl,-rpath,$(MUJOCO_DIR) -lm

# The YRC1000 application itself (motoplus/peg_motoplus.c, unchanged) on a fake MotoPlus
# library whose robot is the MuJoCo model (peg-robot-emulator backend=motoplus). The force
# scale is given explicitly, as a user does after measuring it (docs/controller.md, "Force
# units"); MOTOPLUS_SCALE= builds the application without one (it then refuses force
# control), MOTOPLUS_DEFS adds settings (-DPEG_COMMISSIONING, -DPEG_IMP_M=..., ...).
MOTOPLUS_SCALE ?= -DPEG_FCS_COUNTS_PER_N=100 -DPEG_FCS_COUNTS_PER_NM=1000
MOTOPLUS_DEFS ?=
motoplus-sim: $(BUILD)/peg-motoplus-sim

$(BUILD)/peg-motoplus-sim: $(CORE) motoplus/peg_motoplus.c motoplus/fake/motoPlus.h linux/fake_motoplus.c linux/sim_robot.c linux/sim_cell.c $(HEADERS) | $(BUILD)
	@test -n "$(MUJOCO_LIB)" || { echo "set MUJOCO_DIR to the mujoco package (libmujoco.so.*, include/)"; exit 2; }
	$(CC) $(WARN) $(CFLAGS) -O2 -Iinclude -Imotoplus/fake -Ilinux -isystem $(MUJOCO_DIR)/include \
	    -DPEG_PC_ADDRESS=0x7F000001u -DPEG_MOTOPLUS_DIAGNOSTICS $(MOTOPLUS_SCALE) $(MOTOPLUS_DEFS) -o $@ \
	    $(CORE) motoplus/peg_motoplus.c linux/fake_motoplus.c linux/sim_robot.c linux/sim_cell.c $(MUJOCO_LIB) \
	    -Wl,-rpath,$(MUJOCO_DIR) -lpthread -lm

# The core as a shared library with a C entry point for the Python property tests.
harness: $(BUILD)/libpegharness.so

$(BUILD)/libpegharness.so: $(CORE) tests/harness.c $(HEADERS) | $(BUILD)
	$(CC) $(WARN) $(CFLAGS) -Iinclude -fPIC -shared -o $@ $(CORE) tests/harness.c -lm

# The MotoPlus application compiles with -Werror against the stand-in header (the SDK's
# compiler and header are not here: docs/controller.md).
# Built three ways: without a force scale (it refuses force control), with one, and in
# commissioning mode (a provisional scale).
motoplus-check: | $(BUILD)
	$(CC) $(WARN) -Iinclude -Imotoplus/fake -c motoplus/peg_motoplus.c -o $(BUILD)/peg_motoplus.o
	$(CC) $(WARN) -Iinclude -Imotoplus/fake -DPEG_FCS_COUNTS_PER_N=100 -DPEG_FCS_COUNTS_PER_NM=1000 \
	    -c motoplus/peg_motoplus.c -o $(BUILD)/peg_motoplus_scaled.o
	$(CC) $(WARN) -Iinclude -Imotoplus/fake -DPEG_FCS_COUNTS_PER_N=100 -DPEG_FCS_COUNTS_PER_NM=1000 \
	    -DPEG_COMMISSIONING -c motoplus/peg_motoplus.c -o $(BUILD)/peg_motoplus_commissioning.o

test: $(BUILD)/unit $(BUILD)/fuzz motoplus-check
	$(BUILD)/unit tests/golden_packets.txt
	$(BUILD)/fuzz $(FUZZ_INPUTS) 1

fuzz-long: $(BUILD)/fuzz
	$(BUILD)/fuzz 10000000 7

clean:
	rm -rf $(BUILD)

# Simulation harness for the imu_bridge firmware: build/imu_sim (host, links libsimavr) and
# build/testfw.elf (a small avr-libc test firmware for the harness's own tests).
#
#   make -C firmware/sim            both
#   make -C firmware/sim check      does the toolchain exist? (prints what is missing)
#
# Debian packages: gcc make libsimavr-dev libelf-dev (harness); gcc-avr avr-libc (testfw).

BUILD ?= build
CC ?= cc
CFLAGS ?= -O2 -g
CFLAGS += -std=gnu11 -Wall -Wextra -Werror=implicit-function-declaration
SIMAVR_INC ?= /usr/include/simavr
SIMAVR_LIBS ?= -lsimavr -lelf

AVR_CC ?= avr-gcc
AVR_CFLAGS := -mmcu=atmega328p -DF_CPU=16000000UL -Os -std=gnu11 -Wall -Wextra

HARNESS_SRC := src/harness.c src/feeder.c src/pty_link.c src/vsensor.c
HARNESS_HDR := src/feeder.h src/pty_link.h src/vsensor.h

.PHONY: all clean check
all: $(BUILD)/imu_sim $(BUILD)/testfw.elf

$(BUILD)/imu_sim: $(HARNESS_SRC) $(HARNESS_HDR) | $(BUILD)
	$(CC) $(CFLAGS) -I$(SIMAVR_INC) -Isrc -o $@ $(HARNESS_SRC) $(SIMAVR_LIBS)

$(BUILD)/testfw.elf: testfw/testfw.c | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -o $@ $<

$(BUILD):
	mkdir -p $@

check:
	@missing=""; \
	command -v $(CC) >/dev/null || missing="$$missing $(CC)"; \
	command -v $(AVR_CC) >/dev/null || missing="$$missing $(AVR_CC)(gcc-avr)"; \
	test -f $(SIMAVR_INC)/sim_avr.h || missing="$$missing $(SIMAVR_INC)/sim_avr.h(libsimavr-dev)"; \
	test -f /usr/include/libelf.h || missing="$$missing libelf.h(libelf-dev)"; \
	test -f /usr/lib/avr/include/avr/io.h || missing="$$missing avr/io.h(avr-libc)"; \
	if [ -n "$$missing" ]; then echo "missing:$$missing"; exit 1; fi; echo "toolchain ok"

clean:
	rm -rf $(BUILD)

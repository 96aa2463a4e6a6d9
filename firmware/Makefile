# Build the imu_bridge sketch for an Arduino Nano (ATmega328P, 16 MHz) with plain avr-gcc against
# Debian's arduino-core-avr, without the Arduino IDE. The flags follow the core's platform.txt
# (the IDE's own recipe), so this build and an IDE build of the same folder behave the same.
#
#   make               -> build/imu_bridge.elf and build/imu_bridge.hex, then flash and RAM use
#   make flash PORT=/dev/ttyUSB0   (avrdude; the Nano's old bootloader: make flash BAUD=57600)
#   make clean
#
# Debian: apt-get install gcc-avr avr-libc binutils-avr arduino-core-avr

ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
BUILD ?= build
PORT ?= /dev/ttyUSB0
BAUD ?= 115200

SKETCH := imu_bridge
SKETCH_DIR := $(SKETCH)
CORE_DIR := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/eightanaloginputs
WIRE_DIR := $(ARDUINO_DIR)/libraries/Wire/src

MCU := atmega328p
CC := avr-gcc
CXX := avr-g++
AR := avr-gcc-ar
OBJCOPY := avr-objcopy
SIZE := avr-size
AVRDUDE := avrdude

# Debian's core 1.8.7 with gcc-avr 5.4 needs DECIMAL_DIG defined.
DEFINES := -mmcu=$(MCU) -DF_CPU=16000000L -DARDUINO=10819 -DARDUINO_AVR_NANO -DARDUINO_ARCH_AVR \
	-DDECIMAL_DIG=__DECIMAL_DIG__
INCLUDES := -I$(CORE_DIR) -I$(VARIANT_DIR) -I$(WIRE_DIR) -I$(SKETCH_DIR)
OPT := -g -Os -ffunction-sections -fdata-sections -flto -MMD -MP
CFLAGS := $(OPT) -std=gnu11 -fno-fat-lto-objects
CXXFLAGS := $(OPT) -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics \
	-Wno-error=narrowing
ASFLAGS := -g -x assembler-with-cpp -flto -MMD -MP
LDFLAGS := -mmcu=$(MCU) -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections
# The sketch is held to warnings; the core and Wire are built as the IDE does (warnings off).
SKETCH_WARN := -Wall -Wextra
LIB_WARN := -w

CORE_C := $(wildcard $(CORE_DIR)/*.c)
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))
WIRE_OBJ := $(BUILD)/wire/Wire.cpp.o $(BUILD)/wire/utility/twi.c.o
SKETCH_C := $(wildcard $(SKETCH_DIR)/*.c)
SKETCH_CXX := $(wildcard $(SKETCH_DIR)/*.cpp)
SKETCH_OBJ := $(BUILD)/sketch/$(SKETCH).ino.o \
	$(patsubst $(SKETCH_DIR)/%,$(BUILD)/sketch/%.o,$(SKETCH_C) $(SKETCH_CXX))

ELF := $(BUILD)/$(SKETCH).elf
HEX := $(BUILD)/$(SKETCH).hex

.PHONY: all size flash clean
all: $(HEX) size

size: $(ELF)
	@$(SIZE) --format=avr --mcu=$(MCU) $(ELF) | grep -E 'Program|Data'

$(HEX): $(ELF)
	$(OBJCOPY) -O ihex -R .eeprom $< $@

$(ELF): $(SKETCH_OBJ) $(WIRE_OBJ) $(BUILD)/core.a
	$(CC) $(LDFLAGS) -o $@ $(SKETCH_OBJ) $(WIRE_OBJ) $(BUILD)/core.a -L$(BUILD) -lm

# An archive, as the IDE links the core: only the objects the sketch uses are pulled in (a
# plain object list would keep unused interrupt handlers, such as tone()'s).
$(BUILD)/core.a: $(CORE_OBJ)
	@rm -f $@
	$(AR) rcs $@ $^

# The .ino is C++ once Arduino.h is included, which it does itself.
$(BUILD)/sketch/$(SKETCH).ino.o: $(SKETCH_DIR)/$(SKETCH).ino
	@mkdir -p $(@D)
	$(CXX) -c -x c++ $(CXXFLAGS) $(SKETCH_WARN) $(DEFINES) $(INCLUDES) $< -o $@

$(BUILD)/sketch/%.c.o: $(SKETCH_DIR)/%.c
	@mkdir -p $(@D)
	$(CC) -c $(CFLAGS) $(SKETCH_WARN) $(DEFINES) $(INCLUDES) $< -o $@

$(BUILD)/sketch/%.cpp.o: $(SKETCH_DIR)/%.cpp
	@mkdir -p $(@D)
	$(CXX) -c $(CXXFLAGS) $(SKETCH_WARN) $(DEFINES) $(INCLUDES) $< -o $@

$(BUILD)/wire/%.cpp.o: $(WIRE_DIR)/%.cpp
	@mkdir -p $(@D)
	$(CXX) -c $(CXXFLAGS) $(LIB_WARN) $(DEFINES) $(INCLUDES) $< -o $@

$(BUILD)/wire/%.c.o: $(WIRE_DIR)/%.c
	@mkdir -p $(@D)
	$(CC) -c $(CFLAGS) $(LIB_WARN) $(DEFINES) $(INCLUDES) $< -o $@

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c
	@mkdir -p $(@D)
	$(CC) -c $(CFLAGS) $(LIB_WARN) $(DEFINES) $(INCLUDES) $< -o $@

$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp
	@mkdir -p $(@D)
	$(CXX) -c $(CXXFLAGS) $(LIB_WARN) $(DEFINES) $(INCLUDES) $< -o $@

$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S
	@mkdir -p $(@D)
	$(CC) -c $(ASFLAGS) $(DEFINES) $(INCLUDES) $< -o $@

flash: $(HEX)
	$(AVRDUDE) -p $(MCU) -c arduino -P $(PORT) -b $(BAUD) -D -U flash:w:$(HEX):i

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/*/*.d $(BUILD)/*/*/*.d)

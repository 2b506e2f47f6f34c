# Builds the D.9-compatible sketch (d9) and our own firmware (cable-fw) for the Arduino Uno (ATmega328P, 16 MHz) with
# Debian's avr-gcc, avr-libc and the Arduino core of arduino-core-avr, and the simavr
# harness that runs it (libsimavr-dev). Outputs go to $(BUILD) (default
# target/firmware at the repository root, outside version control).
#
#   make            # both
#   make firmware   # $(BUILD)/d9.elf, d9.hex, cable-fw.elf and cable-fw.hex
#   make cable-fw   # $(BUILD)/cable-fw.elf and cable-fw.hex only
#   make size       # flash and RAM use of both (avr-size -C)
#   make harness    # $(BUILD)/cable-d9-harness
#
# Debian packages: gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev.

ROOT    := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
BUILD   ?= $(ROOT)/../target/firmware
ARDUINO ?= /usr/share/arduino/hardware/arduino/avr
CORE    := $(ARDUINO)/cores/arduino
VARIANT := $(ARDUINO)/variants/standard

MCU   := atmega328p
F_CPU := 16000000L
AVR_CC  := avr-gcc
AVR_CXX := avr-g++
OBJCOPY := avr-objcopy
AVR_SIZE := avr-size

AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10819 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
  -Os -g -Wall -ffunction-sections -fdata-sections \
  -I$(CORE) -I$(VARIANT) -I$(ROOT)/lib/Servo -I$(ROOT)/lib/PinChangeInt
AVR_CFLAGS   := $(AVR_FLAGS) -std=gnu11
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics

CORE_C   := WInterrupts.c hooks.c wiring.c wiring_analog.c wiring_digital.c wiring_pulse.c wiring_shift.c
CORE_CXX := HardwareSerial.cpp HardwareSerial0.cpp Print.cpp Stream.cpp WMath.cpp abi.cpp main.cpp new.cpp
CORE_S   := wiring_pulse.S
CORE_OBJ := $(CORE_C:%.c=$(BUILD)/core/%.c.o) $(CORE_CXX:%.cpp=$(BUILD)/core/%.cpp.o) $(CORE_S:%.S=$(BUILD)/core/%.S.o)
LIB_OBJ  := $(BUILD)/lib/Servo.o $(BUILD)/lib/PinChangeInt.o
SKETCH_OBJ := $(BUILD)/d9.o
FW_OBJ := $(BUILD)/cable-fw.o

CC ?= cc
HARNESS_CFLAGS ?= -O2 -g -Wall -Wextra -std=gnu11
SIMAVR_INC ?= /usr/include/simavr

.PHONY: all firmware cable-fw harness size clean
all: firmware harness
firmware: $(BUILD)/d9.elf $(BUILD)/d9.hex cable-fw
cable-fw: $(BUILD)/cable-fw.elf $(BUILD)/cable-fw.hex
size: $(BUILD)/d9.elf $(BUILD)/cable-fw.elf
	$(AVR_SIZE) -C --mcu=$(MCU) $^
harness: $(BUILD)/cable-d9-harness

$(BUILD)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_FLAGS) -x assembler-with-cpp -c $< -o $@
$(BUILD)/lib/Servo.o: $(ROOT)/lib/Servo/Servo.cpp $(ROOT)/lib/Servo/Servo.h
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/lib/PinChangeInt.o: $(ROOT)/lib/PinChangeInt/PinChangeInt.cpp $(ROOT)/lib/PinChangeInt/PinChangeInt.h
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(SKETCH_OBJ): $(ROOT)/d9/d9.cpp $(ROOT)/lib/Servo/Servo.h $(ROOT)/lib/PinChangeInt/PinChangeInt.h
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@

$(FW_OBJ): $(ROOT)/cable-fw/cable-fw.cpp $(ROOT)/lib/Servo/Servo.h $(ROOT)/lib/PinChangeInt/PinChangeInt.h
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -Wextra -c $< -o $@

$(BUILD)/d9.elf: $(SKETCH_OBJ) $(LIB_OBJ) $(CORE_OBJ)
	$(AVR_CC) -mmcu=$(MCU) -Os -Wl,--gc-sections -o $@ $^ -lm
$(BUILD)/cable-fw.elf: $(FW_OBJ) $(LIB_OBJ) $(CORE_OBJ)
	$(AVR_CC) -mmcu=$(MCU) -Os -Wl,--gc-sections -o $@ $^ -lm
$(BUILD)/%.hex: $(BUILD)/%.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/cable-d9-harness: $(ROOT)/harness/harness.c
	@mkdir -p $(dir $@)
	$(CC) $(HARNESS_CFLAGS) -I$(SIMAVR_INC) -o $@ $< -lsimavr -lm

clean:
	rm -rf $(BUILD)

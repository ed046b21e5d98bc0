# roboeye firmware: AVR builds (Braccio, PCA9685), host unit tests, fuzzer, simavr bridge.
# Everything from Debian packages: gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev
# libelf-dev clang libclang-rt-14-dev. `make` builds all and runs the host unit tests.
BUILD := build
ARDUINO := /usr/share/arduino/hardware/arduino/avr
CORE_SRC := $(ARDUINO)/cores/arduino
VARIANT := $(ARDUINO)/variants/standard
WIRE := $(ARDUINO)/libraries/Wire/src

MCU := atmega328p
F_CPU := 16000000L
# Uno: 32 KB flash minus the 512-byte bootloader; 2 KB RAM of which at least
# STACK_HEADROOM bytes must stay free for the stack (static RAM is .data + .bss).
FLASH_LIMIT := 32256
RAM_SIZE := 2048
STACK_HEADROOM := 512
# Extra options, e.g. make EXTRA_DEFS='-DROBOEYE_MAX_POINTS=120 -DROBOEYE_WATCHDOG_MS=2000'
EXTRA_DEFS ?=

AVR_CC := avr-gcc
AVR_CXX := avr-g++
AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
  -DDECIMAL_DIG=__DECIMAL_DIG__ -Os -ffunction-sections -fdata-sections -flto -Wall \
  -I$(CORE_SRC) -I$(VARIANT) -I$(WIRE) -I$(WIRE)/utility
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fpermissive
AVR_CFLAGS := $(AVR_FLAGS) -std=gnu11
AVR_LDFLAGS := -mmcu=$(MCU) -Os -flto -fuse-linker-plugin -Wl,--gc-sections

CORE_OBJS := $(patsubst $(CORE_SRC)/%,$(BUILD)/arduino/%.o,$(wildcard $(CORE_SRC)/*.c $(CORE_SRC)/*.cpp $(CORE_SRC)/*.S))
WIRE_OBJS := $(BUILD)/arduino/Wire.cpp.o $(BUILD)/arduino/twi.c.o
FW_CORE := core/crc16.cpp core/frame.cpp core/motion.cpp core/controller.cpp
HEADERS := $(wildcard core/*.h src/*.h)
BRACCIO_SRC := $(FW_CORE) src/main.cpp src/servo_timer1.cpp src/soft_start.cpp
PCA_SRC := $(FW_CORE) src/main.cpp src/pca9685.cpp

BRACCIO_ELF := $(BUILD)/roboeye-braccio.elf
PCA_ELF := $(BUILD)/roboeye-pca9685.elf
HOST_TEST := $(BUILD)/host/test_core
FUZZER := $(BUILD)/fuzz/fuzz_link
BRIDGE := $(BUILD)/sim/bridge
PROBE_ELF := $(BUILD)/sim/pca9685-probe.elf

FUZZ_RUNS ?= 10000000
FUZZ_JOBS ?= 1
FUZZ_CORPUS := $(BUILD)/fuzz/corpus

.PHONY: all elves size test fuzz fuzz-run clean
all: elves $(HOST_TEST) $(FUZZER) $(BRIDGE) $(PROBE_ELF) size test

elves: $(BRACCIO_ELF) $(PCA_ELF) $(BRACCIO_ELF:.elf=.hex) $(PCA_ELF:.elf=.hex)

# ---------------------------------------------------------------------- Arduino core (Debian)
$(BUILD)/arduino/%.c.o: $(CORE_SRC)/%.c
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@
$(BUILD)/arduino/%.cpp.o: $(CORE_SRC)/%.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/arduino/%.S.o: $(CORE_SRC)/%.S
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_FLAGS) -x assembler-with-cpp -c $< -o $@
$(BUILD)/arduino/Wire.cpp.o: $(WIRE)/Wire.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/arduino/twi.c.o: $(WIRE)/utility/twi.c
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@
$(BUILD)/arduino/libcore.a: $(CORE_OBJS)
	avr-gcc-ar rcs $@ $^

# -------------------------------------------------------------------------------- firmware
$(BUILD)/braccio/%.o: %.cpp $(HEADERS)
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) $(EXTRA_DEFS) -c $< -o $@
$(BUILD)/pca9685/%.o: %.cpp $(HEADERS)
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) -DROBOEYE_PCA9685 $(EXTRA_DEFS) -c $< -o $@

$(BRACCIO_ELF): $(patsubst %.cpp,$(BUILD)/braccio/%.o,$(BRACCIO_SRC)) $(BUILD)/arduino/libcore.a
	$(AVR_CXX) $(AVR_LDFLAGS) $^ -lm -o $@
$(PCA_ELF): $(patsubst %.cpp,$(BUILD)/pca9685/%.o,$(PCA_SRC)) $(WIRE_OBJS) $(BUILD)/arduino/libcore.a
	$(AVR_CXX) $(AVR_LDFLAGS) $^ -lm -o $@
%.hex: %.elf
	avr-objcopy -O ihex -R .eeprom $< $@

# Flash = .text + .data, static RAM = .data + .bss; fails when a build does not fit an Uno.
size: elves
	@for elf in $(BRACCIO_ELF) $(PCA_ELF); do \
	  avr-size $$elf | awk -v elf=$$elf -v fl=$(FLASH_LIMIT) -v ram=$(RAM_SIZE) -v head=$(STACK_HEADROOM) \
	    'NR==2 { flash=$$1+$$2; sram=$$2+$$3; free=ram-sram; \
	      printf "%s: flash %d of %d bytes (%.1f%%), static RAM %d of %d bytes (%.1f%%), %d left for the stack\n", \
	        elf, flash, fl, 100*flash/fl, sram, ram, 100*sram/ram, free; \
	      if (flash > fl || free < head) { print "  does not fit an Uno with " head " bytes of stack headroom"; exit 1 } }' || exit 1; \
	done

# ------------------------------------------------------------------------ host unit tests
HOST_CXX := g++
HOST_FLAGS := -std=c++17 -O1 -g -Wall -Wextra -Werror -fsanitize=address,undefined -fno-sanitize-recover=all
$(HOST_TEST): $(FW_CORE) tests/test_core.cpp tests/harness.h $(HEADERS)
	@mkdir -p $(@D)
	$(HOST_CXX) $(HOST_FLAGS) $(FW_CORE) tests/test_core.cpp -o $@
test: $(HOST_TEST)
	$(HOST_TEST)

# -------------------------------------------------------------------------------- fuzzing
$(FUZZER): $(FW_CORE) fuzz/fuzz_link.cpp $(HEADERS)
	@mkdir -p $(@D)
	clang++ -std=c++17 -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize=vptr -fno-sanitize-recover=all $(FW_CORE) fuzz/fuzz_link.cpp -o $@
# The documented run: FUZZ_RUNS inputs in all (default 10 million) split over FUZZ_JOBS
# processes; corpus and logs (fuzz-N.log with FUZZ_JOBS > 1) kept in build/fuzz/.
fuzz-run: $(FUZZER)
	@mkdir -p $(FUZZ_CORPUS)
	cd $(BUILD)/fuzz && ./fuzz_link -runs=$$(( $(FUZZ_RUNS) / $(FUZZ_JOBS) )) -max_len=512 -print_final_stats=1 \
	  $$( [ $(FUZZ_JOBS) -gt 1 ] && echo -jobs=$(FUZZ_JOBS) -workers=$(FUZZ_JOBS) ) corpus ../../fuzz/seeds
fuzz: fuzz-run

# ------------------------------------------------------------------------- simavr bridge
$(BRIDGE): sim/bridge.c
	@mkdir -p $(@D)
	gcc -O2 -Wall -Wextra -std=gnu11 -I/usr/include/simavr -I/usr/include/simavr/parts $< -o $@ -lsimavr -lelf -lpthread -lutil -lm

# A test sketch for the bridge's PCA9685 model (tests/firmware/test_sim_pca9685_model.py).
$(PROBE_ELF): sim/pca9685_probe.cpp $(WIRE_OBJS) $(BUILD)/arduino/libcore.a
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $(BUILD)/sim/pca9685_probe.o
	$(AVR_CXX) $(AVR_LDFLAGS) $(BUILD)/sim/pca9685_probe.o $(WIRE_OBJS) $(BUILD)/arduino/libcore.a -lm -o $@

# ------------------------------------------------ the original RoboEye firmware (simavr)
# Never committed: tests/control/legacy_firmware.py joins the three .ino files of a checkout
# of claudioverardo/roboeye outside this repository into SKETCH (as the Arduino IDE does:
# the files in order, Arduino.h and the function prototypes first) and builds it here, with
# the avr sources of the Arduino Servo library (SERVO: a checkout of arduino-libraries/Servo).
.PHONY: original
original: $(BUILD)/arduino/libcore.a
	@test -n "$(SKETCH)" -a -n "$(SERVO)" -a -n "$(ORIGINAL_ELF)" || \
	  { echo "usage: make original SKETCH=sketch.cpp SERVO=servo-checkout ORIGINAL_ELF=out.elf" >&2; exit 2; }
	@mkdir -p $(dir $(ORIGINAL_ELF))
	$(AVR_CXX) $(AVR_CXXFLAGS) -I$(SERVO)/src -c $(SKETCH) -o $(ORIGINAL_ELF:.elf=-sketch.o)
	$(AVR_CXX) $(AVR_CXXFLAGS) -I$(SERVO)/src -c $(SERVO)/src/avr/Servo.cpp -o $(ORIGINAL_ELF:.elf=-servo.o)
	$(AVR_CXX) $(AVR_LDFLAGS) $(ORIGINAL_ELF:.elf=-sketch.o) $(ORIGINAL_ELF:.elf=-servo.o) \
	  $(BUILD)/arduino/libcore.a -lm -o $(ORIGINAL_ELF)

clean:
	rm -rf $(BUILD)

# Firmware of the HIL controller (Arduino UNO: ATmega328P, 16 MHz) and its emulator.
#
#   make -C firmware                 build/asmc.elf + .hex (the firmware),
#                                    build/codec_test.elf (wire-format check on the board),
#                                    build/hilsim (the simavr harness)
#   make -C firmware BAUD=500000     another UART baud (must equal hil.baud in the config;
#                                    refused unless the 16 MHz clock makes it within 2.5 %)
#   make -C firmware upload PORT=/dev/ttyACM0   flash a real UNO through its bootloader
#   make -C firmware size            flash / RAM use
#
# Needs gcc-avr, avr-libc (firmware) and libsimavr-dev (harness); avrdude for upload.

MCU      ?= atmega328p
F_CPU    ?= 16000000UL
BAUD     ?= 1000000
PORT     ?= /dev/ttyACM0
BUILD    ?= build

AVR_CC   ?= avr-gcc
OBJCOPY  ?= avr-objcopy
AVR_SIZE ?= avr-size
AVRDUDE  ?= avrdude
CC       ?= cc

AVR_CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DBAUD=$(BAUD)UL -Os -std=gnu99 -Wall -Wextra \
             -ffunction-sections -fdata-sections -Isrc
AVR_LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections -lm

# libsimavr: pkg-config fails without libelf-dev and wants GL for the parts library,
# so the flags are given by hand (HIL-NOTES).
SIMAVR_INC ?= /usr/include/simavr
SIM_CFLAGS = -O2 -std=gnu99 -Wall -Wextra -I$(SIMAVR_INC) -I$(SIMAVR_INC)/parts -I$(SIMAVR_INC)/avr
SIM_LIBS   = -lsimavr -lpthread -lutil

FW_SRC = src/main.c src/asmc.c src/wire.c
FW_HDR = src/asmc.h src/wire.h

.PHONY: all firmware sim size upload clean host-test
all: firmware sim
firmware: $(BUILD)/asmc.elf $(BUILD)/asmc.hex $(BUILD)/codec_test.elf
sim: $(BUILD)/hilsim

# The baud is compiled in: rebuild when it changes.
$(BUILD)/baud.$(BAUD):
	@mkdir -p $(BUILD)
	@rm -f $(BUILD)/baud.*
	@touch $@

$(BUILD)/asmc.elf: $(FW_SRC) $(FW_HDR) $(BUILD)/baud.$(BAUD) Makefile
	@mkdir -p $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(FW_SRC) -o $@ $(AVR_LDFLAGS)

$(BUILD)/codec_test.elf: test/codec_test.c test/vectors.h src/wire.c src/wire.h $(BUILD)/baud.$(BAUD) Makefile
	@mkdir -p $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -Itest test/codec_test.c src/wire.c -o $@ $(AVR_LDFLAGS)

$(BUILD)/asmc.hex: $(BUILD)/asmc.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/hilsim: sim/hilsim.c Makefile
	@mkdir -p $(BUILD)
	$(CC) $(SIM_CFLAGS) $< -o $@ $(SIM_LIBS)

size: $(BUILD)/asmc.elf
	$(AVR_SIZE) --format=avr --mcu=$(MCU) $<

# Arduino UNO bootloader (optiboot): 115200 baud, programmer "arduino".
upload: $(BUILD)/asmc.hex
	$(AVRDUDE) -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)

# The codec check on the host compiler (quick; the emulator test runs it on the AVR).
host-test: test/codec_test.c test/vectors.h src/wire.c src/wire.h
	@mkdir -p $(BUILD)
	$(CC) -O2 -std=gnu99 -Wall -Wextra -Isrc -Itest test/codec_test.c src/wire.c -o $(BUILD)/codec_test_host
	$(BUILD)/codec_test_host

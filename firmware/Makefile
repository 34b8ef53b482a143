# Host build of the firmware's portable C (protocol, safety, device core) for the tests:
#   make -C firmware            -> build/peer (pty peer) and build/check (vector driver)
#   make -C firmware BUILD=DIR  -> the same into DIR (the tests build into a temp dir)
# The Teensy sketch (teensy/tusk_teensy/) compiles the same src/ files with Teensyduino.
CC      ?= gcc
CFLAGS  ?= -std=c99 -O2 -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion -Werror
BUILD   ?= build
SRC     := src/tusk_protocol.c src/tusk_safety.c src/tusk_device.c
HEADERS := $(wildcard src/*.h)

.PHONY: all clean
all: $(BUILD)/peer $(BUILD)/check

$(BUILD)/peer: host/peer.c $(SRC) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ host/peer.c $(SRC) -lm

$(BUILD)/check: host/check.c $(SRC) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ host/check.c $(SRC) -lm

clean:
	rm -rf $(BUILD)

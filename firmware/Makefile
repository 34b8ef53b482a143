# Host build of the firmware's portable C (protocol, safety, device core) for the tests:
#   make -C firmware            -> build/peer (pty peer), build/check (vector driver) and
#                                  build/sketch_check (the Teensy sketch on host stand-ins)
#   make -C firmware BUILD=DIR  -> the same into DIR
# The tests build the same way through tusk.io.firmware.cpeer.build (no make needed). The Teensy sketch
# (teensy/tusk_teensy/) compiles src/ as an Arduino library: see library.properties.
CC      ?= gcc
CXX     ?= g++
CFLAGS  ?= -std=c99 -O2 -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion -Werror
BUILD   ?= build
SRC     := src/tusk_protocol.c src/tusk_safety.c src/tusk_device.c
OBJ     := $(SRC:src/%.c=$(BUILD)/%.o)
HEADERS := $(wildcard src/*.h)

.PHONY: all clean
all: $(BUILD)/peer $(BUILD)/check $(BUILD)/sketch_check

$(BUILD)/%.o: src/%.c $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -c -o $@ $<

$(BUILD)/peer: host/peer.c $(OBJ)
	$(CC) $(CFLAGS) -o $@ $^ -lm

$(BUILD)/check: host/check.c $(OBJ)
	$(CC) $(CFLAGS) -o $@ $^ -lm

$(BUILD)/sketch_check: host/sketch_check.cpp teensy/tusk_teensy/tusk_teensy.ino $(OBJ) $(wildcard host/arduino/*.h)
	$(CXX) -std=c++17 -O2 -Wall -Wextra -Werror -Ihost/arduino -Isrc -o $@ host/sketch_check.cpp $(OBJ) -lm

clean:
	rm -rf $(BUILD)

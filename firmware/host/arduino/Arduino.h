// Minimal stand-ins for the Arduino/Teensyduino API that tusk_teensy.ino uses, so the sketch
// compiles and runs on the host (firmware/host/sketch_check.cpp). Not a Teensy emulator.
#pragma once
#include <stddef.h>
#include <stdint.h>

enum { A0 = 14, A1, A2, A3, A4, A5, A6, A7, A8, A9, A10, A11, A12, A13, A14 = 38, A15, A16, A17 };

uint32_t micros();
void delay(unsigned long ms);
int analogRead(uint8_t pin);
void analogReadResolution(unsigned bits);
void analogReadAveraging(unsigned n);

class HostSerial {
public:
    void begin(unsigned long) {}
    int available();
    int availableForWrite();
    size_t write(const uint8_t *buf, size_t len);
    size_t readBytes(char *buf, size_t len);
    size_t println(const char *text);
};
extern HostSerial Serial;

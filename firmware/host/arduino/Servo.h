// Host stand-in for the Arduino Servo library (see Arduino.h here).
#pragma once
#include <stdint.h>

class Servo {
public:
    uint8_t attach(int pin) { pin_ = pin; return 1; }
    void writeMicroseconds(int us) { us_ = us; }
    int readMicroseconds() const { return us_; }
    int pin() const { return pin_; }

private:
    int pin_ = -1;
    int us_ = 0;
};

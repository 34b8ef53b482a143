// Runs firmware/teensy/tusk_teensy/tusk_teensy.ino on the host against the stand-ins in
// host/arduino/, on a simulated clock: the sketch's glue (pins, scaling, write checks) with
// the real protocol and safety code. Input bytes (host -> Teensy) come on stdin, all at once;
// the USB output goes to stdout as raw bytes; the servo pulses at the end to stderr.
//
//   sketch_check MS [TX_ROOM [INPUT_AT_MS]]
//     run MS simulated milliseconds; TX_ROOM: free USB buffer bytes; INPUT_AT_MS: when the
//     input bytes arrive (all at once)
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <vector>

#include "Arduino.h"

static uint32_t now_us = 0;
static std::vector<uint8_t> input;
static size_t input_at = 0;
static uint32_t input_from_us = 0;
static int tx_room = 4096;
static bool zeroed = false;
HostSerial Serial;

uint32_t micros() { return now_us; }
void delay(unsigned long ms) { now_us += (uint32_t)(ms * 1000); }
void analogReadResolution(unsigned) {}
void analogReadAveraging(unsigned) {}
// 2048 counts while the sketch takes its zero offsets, then 2048 + 10 * channel
int analogRead(uint8_t pin)
{
    int channel = pin >= A14 ? 14 + (pin - A14) : pin - A0;
    return zeroed ? 2048 + 10 * channel : 2048;
}

int HostSerial::available() { return now_us < input_from_us ? 0 : (int)(input.size() - input_at); }
int HostSerial::availableForWrite() { return tx_room; }
size_t HostSerial::write(const uint8_t *buf, size_t len)
{
    fwrite(buf, 1, len, stdout);
    return len;
}
size_t HostSerial::readBytes(char *buf, size_t len)
{
    size_t n = 0;
    while (n < len && input_at < input.size()) buf[n++] = (char)input[input_at++];
    return n;
}
size_t HostSerial::println(const char *text) { return fprintf(stderr, "%s\n", text); }

#include "../teensy/tusk_teensy/tusk_teensy.ino"

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: sketch_check MS [TX_ROOM]\n");
        return 2;
    }
    long ms = atol(argv[1]);
    if (argc > 2) tx_room = atoi(argv[2]);
    if (argc > 3) input_from_us = (uint32_t)(atol(argv[3]) * 1000);
    int c;
    while ((c = getchar()) != EOF) input.push_back((uint8_t)c);
    setup();
    zeroed = true;
    now_us = 0;  // the boot (zeroing) is not part of the simulated run
    for (uint32_t end = (uint32_t)(ms * 1000); now_us < end; now_us += 100) {
        loop();
    }
    for (unsigned i = 0; i < TUSK_N_SERVO; ++i) fprintf(stderr, "%d ", servos[i].readMicroseconds());
    fprintf(stderr, "\n");
    return 0;
}

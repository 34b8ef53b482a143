// tusk_teensy.ino - the Teensy 4.1 end of tusk's onboard link (protocol v1, docs/protocol.md).
//
// Reads 17 pressure sensors (10 five-hole-probe ports, 7 wing taps) at a fixed rate, sends them
// to the host over USB serial, and drives 4 servos from the host's commands, with the safety
// logic of firmware/src/tusk_safety.c: boots at trim in failsafe, trips to trim when no valid
// command arrives for the watchdog time, rejects stale or duplicate commands, clamps to limits,
// and never blocks on a write (frames are dropped and counted when the host stops reading).
//
// Build: firmware/ is an Arduino library ("tusk", firmware/library.properties); install it
// (Sketch > Include Library > Add .ZIP Library, or a symlink in ~/Arduino/libraries), or
//   arduino-cli compile --fqbn teensy:avr:teensy41 --library firmware firmware/teensy/tusk_teensy
// Set the configuration block below for your airframe before flying anything.

#include <Arduino.h>
#include <Servo.h>

#include <tusk_device.h>

// ---- configuration --------------------------------------------------------------------------
static const uint32_t SENSOR_PERIOD_US = 2500;  // 400 Hz
static const uint32_t WATCHDOG_US = 50000;      // 50 ms without a valid command -> trim
static const char FIRMWARE_ID[] = "tusk-teensy-1.0";

// Servos in tusk's order la, ra, el, ru (docs/protocol.md "Conventions"). Limits +-25 deg as in
// the UMN servo model (shared/REFERENCES.md "Servos"); the pulse mapping and its sign depend on
// the linkage: calibrate each surface with a protractor.
static const uint8_t SERVO_PIN[TUSK_N_SERVO] = {2, 3, 4, 5};
static const float LOWER_DEG[TUSK_N_SERVO] = {-25.0f, -25.0f, -25.0f, -25.0f};
static const float UPPER_DEG[TUSK_N_SERVO] = {25.0f, 25.0f, 25.0f, 25.0f};
static const float TRIM_DEG[TUSK_N_SERVO] = {0.0f, 0.0f, 0.0f, 0.0f};
static const float CENTER_US[TUSK_N_SERVO] = {1500.0f, 1500.0f, 1500.0f, 1500.0f};
static const float US_PER_DEG[TUSK_N_SERVO] = {10.0f, -10.0f, 10.0f, 10.0f};

// Pressure sensors on analog pins: probe0 p1..p5, probe1 p1..p5, then taps ps0..ps6.
static const uint8_t N_PRESSURE = TUSK_N_PROBE + TUSK_N_TAP;
static const uint8_t PRESSURE_PIN[N_PRESSURE] = {A0, A1, A2, A3, A4, A5, A6, A7, A8,
                                                 A9, A10, A11, A12, A13, A14, A15, A16};
// Counts -> Pa. Example: an NXP MPXV7002DP (Vout = Vs (0.2 P[kPa] + 0.5), so 1 V/kPa at Vs =
// 5 V; datasheet transfer function) through a 2:3 divider into the 3.3 V, 12-bit ADC:
// 3.3 V / 4096 / (0.667 V/kPa) = 1.21 Pa per count. Set each channel for your sensors.
static const float PA_PER_COUNT = 3.3f / 4096.0f / 0.667f * 1000.0f;
static const int ADC_BITS = 12;
static const int ADC_MAX = (1 << ADC_BITS) - 1;
// Zero offsets are taken at boot: power up with the tunnel (or the aircraft) at rest.
static const int ZERO_SAMPLES = 256;

// ---- state ----------------------------------------------------------------------------------
static Servo servos[TUSK_N_SERVO];
static float zero_counts[N_PRESSURE];
static tusk_device_t device;

// Write a whole frame or nothing: Serial.write blocks for about 120 ms when the host stops
// reading (shared/REFERENCES.md "Serial link"), so check the room first.
static int port_write(void *ctx, const uint8_t *wire, size_t len)
{
    (void)ctx;
    if (Serial.availableForWrite() < (int)len) {
        return 0;
    }
    Serial.write(wire, len);
    return 1;
}

static int port_sample(void *ctx, const float output_deg[TUSK_N_SERVO], tusk_sensor_t *frame)
{
    (void)ctx;
    int fault = 0;
    for (uint8_t i = 0; i < N_PRESSURE; ++i) {
        int counts = analogRead(PRESSURE_PIN[i]);
        fault |= counts <= 0 || counts >= ADC_MAX;  // a saturated sensor reads nothing useful
        float pa = ((float)counts - zero_counts[i]) * PA_PER_COUNT;
        if (i < TUSK_N_PROBE) {
            frame->probe_pa[i] = pa;
        } else {
            frame->tap_pa[i - TUSK_N_PROBE] = pa;
        }
    }
    // hobby servos report no position: the applied position is what they are told
    for (uint8_t i = 0; i < TUSK_N_SERVO; ++i) {
        frame->servo_deg[i] = output_deg[i];
    }
    return fault;
}

static void port_actuate(void *ctx, const float output_deg[TUSK_N_SERVO])
{
    (void)ctx;
    for (uint8_t i = 0; i < TUSK_N_SERVO; ++i) {
        servos[i].writeMicroseconds((int)(CENTER_US[i] + US_PER_DEG[i] * output_deg[i] + 0.5f));
    }
}

static uint32_t port_micros(void *ctx)
{
    (void)ctx;
    return micros();  // wraps every 71.6 min; the core only uses differences
}

void setup()
{
    Serial.begin(115200);  // USB serial: the baud setting is ignored
    analogReadResolution(ADC_BITS);
    analogReadAveraging(4);
    for (uint8_t i = 0; i < TUSK_N_SERVO; ++i) {
        servos[i].attach(SERVO_PIN[i]);
    }
    for (uint8_t i = 0; i < N_PRESSURE; ++i) {
        long sum = 0;
        for (int k = 0; k < ZERO_SAMPLES; ++k) {
            sum += analogRead(PRESSURE_PIN[i]);
        }
        zero_counts[i] = (float)sum / ZERO_SAMPLES;
    }
    tusk_device_config_t cfg;
    for (uint8_t i = 0; i < TUSK_N_SERVO; ++i) {
        cfg.safety.lower_deg[i] = LOWER_DEG[i];
        cfg.safety.upper_deg[i] = UPPER_DEG[i];
        cfg.safety.trim_deg[i] = TRIM_DEG[i];
    }
    cfg.safety.watchdog_us = WATCHDOG_US;
    cfg.sensor_period_us = SENSOR_PERIOD_US;
    cfg.firmware_id = FIRMWARE_ID;
    tusk_port_t port = {port_write, port_sample, port_actuate, port_micros, NULL};
    if (tusk_device_init(&device, &cfg, &port, micros()) != 0) {
        // inconsistent limits: hold trim forever and say why (the host sees no HELLO)
        for (;;) {
            port_actuate(NULL, TRIM_DEG);
            Serial.println("tusk: invalid servo limits or trim in the sketch configuration");
            delay(1000);
        }
    }
}

void loop()
{
    uint8_t buf[64];
    int n;
    while ((n = Serial.available()) > 0) {
        size_t got = Serial.readBytes((char *)buf, n < (int)sizeof buf ? (size_t)n : sizeof buf);
        tusk_device_rx(&device, buf, got, micros());
    }
    tusk_device_poll(&device, micros());
}

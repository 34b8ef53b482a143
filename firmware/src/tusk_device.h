/* The device side of the protocol: receive bytes, dispatch frames to the safety logic, answer
 * HELLO and TIME_SYNC, send sensor frames on an absolute schedule, never block on writes.
 *
 * A port (the Teensy sketch, or firmware/host/peer.c on a pty) supplies four callbacks and
 * calls tusk_device_rx() with whatever bytes arrived and tusk_device_poll() often (at least
 * once per sensor period; tusk_device_due_in_us() says how long it may sleep).
 */
#ifndef TUSK_DEVICE_H
#define TUSK_DEVICE_H

#include <stddef.h>
#include <stdint.h>

#include "tusk_protocol.h"
#include "tusk_safety.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    /* Write one whole frame or nothing, without blocking: return 1 when written, 0 when
     * dropped (no room: the host is not reading). Teensy: check Serial.availableForWrite()
     * first, since Serial.write blocks for about 120 ms when the host stops reading. */
    int (*write)(void *ctx, const uint8_t *wire, size_t len);
    /* Fill probe_pa, tap_pa and servo_deg (the applied positions) of *frame; seq and t_us are
     * already set. Return nonzero on a sensor fault (reported in the status flags). */
    int (*sample)(void *ctx, const float output_deg[TUSK_N_SERVO], tusk_sensor_t *frame);
    /* Drive the servos to output_deg (called after every change and every sensor period). */
    void (*actuate)(void *ctx, const float output_deg[TUSK_N_SERVO]);
    /* The MCU clock in us (wraps at 2^32), read just before a TIME_SYNC reply is sent. */
    uint32_t (*micros)(void *ctx);
    void *ctx;
} tusk_port_t;

/* Sample times kept to age the frame a command answers: 32 frames = 80 ms at 400 Hz, more
 * than the watchdog; a command answering an older frame is stale whatever its age. */
#define TUSK_REF_RING 32u

typedef struct {
    tusk_safety_config_t safety;
    uint32_t sensor_period_us;
    const char *firmware_id; /* up to 16 ASCII characters */
} tusk_device_config_t;

typedef struct {
    tusk_device_config_t cfg;
    tusk_port_t port;
    tusk_safety_t safety;
    uint8_t rx[TUSK_MAX_WIRE];
    size_t rx_len;
    uint32_t rx_discarded; /* bytes of an oversize packet skipped so far */
    uint32_t seq; /* of the next sensor frame */
    uint32_t sent_t_us[TUSK_REF_RING]; /* sample times of the last frames, by seq */
    uint32_t next_due_us;
    uint32_t overruns; /* sensor deadlines missed by more than one period */
    uint16_t tx_dropped;
    uint16_t rx_bad;
    uint8_t dropped_since_sensor;
} tusk_device_t;

/* Returns 0, or -1 for an invalid configuration (see tusk_safety_init; period 0). Sends the
 * boot HELLO and schedules the first sensor frame at now_us. */
int tusk_device_init(tusk_device_t *d, const tusk_device_config_t *cfg, const tusk_port_t *port,
                     uint32_t now_us);

/* Feed received bytes (any split); frames are handled at now_us. */
void tusk_device_rx(tusk_device_t *d, const uint8_t *bytes, size_t n, uint32_t now_us);

/* Watchdog, then a sensor frame if one is due at now_us. */
void tusk_device_poll(tusk_device_t *d, uint32_t now_us);

/* Microseconds from now_us until the next sensor frame or watchdog deadline (0 if due). */
uint32_t tusk_device_due_in_us(const tusk_device_t *d, uint32_t now_us);

#ifdef __cplusplus
}
#endif

#endif /* TUSK_DEVICE_H */

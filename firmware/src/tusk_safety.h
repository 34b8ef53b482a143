/* Servo safety on the microcontroller: arming, failsafe, command watchdog, sequence checks
 * and clamping. Pure logic on a caller-supplied microsecond clock; no I/O.
 *
 * States (see docs/protocol.md, "Arming and failsafe"):
 *   boot, after HELLO or DISARM : not armed, FAILSAFE, output at trim
 *   live                        : ARMED, commands applied (clamped)
 *   tripped                     : ARMED + FAILSAFE + WATCHDOG, output at trim, waiting for an
 *                                 explicit re-arm (a command with the ARM flag)
 * The watchdog trips when no command has been accepted for watchdog_us while live. A command
 * must also be fresh: computed from a sample taken less than watchdog_us ago (ref_age_us), so
 * commands that queued up while the device stalled cannot feed the watchdog; DISARM, which only
 * makes things safer, is taken however old.
 *
 * The Python twin is tusk/io/device/safety.py; both run the scenarios in firmware/vectors/.
 */
#ifndef TUSK_SAFETY_H
#define TUSK_SAFETY_H

#include <stdint.h>

#include "tusk_protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    float lower_deg[TUSK_N_SERVO];
    float upper_deg[TUSK_N_SERVO];
    float trim_deg[TUSK_N_SERVO];
    uint32_t watchdog_us;
} tusk_safety_config_t;

typedef struct {
    tusk_safety_config_t cfg;
    float output_deg[TUSK_N_SERVO]; /* what the servos are told */
    uint16_t status;                /* TUSK_STATUS_ARMED | FAILSAFE | WATCHDOG | CLAMPED */
    uint8_t have_seq;
    uint32_t last_seq;
    uint32_t last_cmd_us;
    uint16_t cmd_rejected;
} tusk_safety_t;

/* Returns 0, or -1 when the limits are inconsistent (lower > trim or trim > upper, NaN) or the
 * watchdog is 0; the state is then at trim (or 0 where the trim is NaN) in failsafe anyway. */
int tusk_safety_init(tusk_safety_t *s, const tusk_safety_config_t *cfg);

/* A new host session (HELLO): forget the sequence, disarm, go to trim. */
void tusk_safety_reset_session(tusk_safety_t *s);

/* Offer a command received at now_us, computed from a sample taken ref_age_us ago
 * (UINT32_MAX: unknown). Returns TUSK_OK when accepted, else TUSK_ERR_BAD_VALUE,
 * TUSK_ERR_STALE_SEQ or TUSK_ERR_STALE_DATA, checked in that order (counted in cmd_rejected;
 * the state is unchanged). */
tusk_error_code_t tusk_safety_command(tusk_safety_t *s, const tusk_command_t *cmd,
                                      uint32_t now_us, uint32_t ref_age_us);

/* Run the watchdog at now_us (wrap-safe: only differences of the clock are used). */
void tusk_safety_poll(tusk_safety_t *s, uint32_t now_us);

#ifdef __cplusplus
}
#endif

#endif /* TUSK_SAFETY_H */

/* Servo safety logic: see tusk_safety.h. */
#include "tusk_safety.h"

#include <math.h>
#include <string.h>

static void go_to_trim(tusk_safety_t *s)
{
    memcpy(s->output_deg, s->cfg.trim_deg, sizeof s->output_deg);
    s->status = (uint16_t)((s->status | TUSK_STATUS_FAILSAFE) & ~TUSK_STATUS_CLAMPED);
}

int tusk_safety_init(tusk_safety_t *s, const tusk_safety_config_t *cfg)
{
    int ok = cfg->watchdog_us > 0;
    memset(s, 0, sizeof *s);
    s->cfg = *cfg;
    for (unsigned i = 0; i < TUSK_N_SERVO; ++i) {
        /* written so that NaN fails every comparison */
        if (!(cfg->lower_deg[i] <= cfg->trim_deg[i] && cfg->trim_deg[i] <= cfg->upper_deg[i])) {
            ok = 0;
        }
        if (!isfinite(s->cfg.trim_deg[i])) {
            s->cfg.trim_deg[i] = 0.0f;
        }
    }
    go_to_trim(s);
    return ok ? 0 : -1;
}

void tusk_safety_reset_session(tusk_safety_t *s)
{
    s->have_seq = 0;
    s->last_seq = 0;
    s->status = (uint16_t)(s->status & ~(TUSK_STATUS_ARMED | TUSK_STATUS_WATCHDOG));
    go_to_trim(s);
}

tusk_error_code_t tusk_safety_command(tusk_safety_t *s, const tusk_command_t *cmd,
                                      uint32_t now_us, uint32_t ref_age_us)
{
    int bad = (cmd->flags & TUSK_CMD_ARM) && (cmd->flags & TUSK_CMD_DISARM);
    for (unsigned i = 0; i < TUSK_N_SERVO; ++i) {
        bad |= !isfinite(cmd->u_deg[i]);
    }
    if (bad) {
        ++s->cmd_rejected;
        return TUSK_ERR_BAD_VALUE;
    }
    /* serial-number arithmetic: newer means ahead by 1 .. 2^31 - 1 */
    if (s->have_seq && (int32_t)(cmd->seq - s->last_seq) <= 0) {
        ++s->cmd_rejected;
        return TUSK_ERR_STALE_SEQ;
    }
    if (ref_age_us >= s->cfg.watchdog_us && !(cmd->flags & TUSK_CMD_DISARM)) {
        ++s->cmd_rejected;
        return TUSK_ERR_STALE_DATA;
    }
    s->have_seq = 1;
    s->last_seq = cmd->seq;
    s->last_cmd_us = now_us;
    if (cmd->flags & TUSK_CMD_DISARM) {
        s->status = (uint16_t)(s->status & ~(TUSK_STATUS_ARMED | TUSK_STATUS_WATCHDOG));
        go_to_trim(s);
        return TUSK_OK;
    }
    if (cmd->flags & TUSK_CMD_ARM) {
        s->status = (uint16_t)((s->status | TUSK_STATUS_ARMED) &
                               ~(TUSK_STATUS_FAILSAFE | TUSK_STATUS_WATCHDOG));
    }
    if (s->status & TUSK_STATUS_FAILSAFE) {
        return TUSK_OK; /* accepted, not applied: failsafe holds until an explicit re-arm */
    }
    int clamped = 0;
    for (unsigned i = 0; i < TUSK_N_SERVO; ++i) {
        float u = cmd->u_deg[i];
        if (u < s->cfg.lower_deg[i]) {
            u = s->cfg.lower_deg[i];
            clamped = 1;
        } else if (u > s->cfg.upper_deg[i]) {
            u = s->cfg.upper_deg[i];
            clamped = 1;
        }
        s->output_deg[i] = u;
    }
    s->status = (uint16_t)(clamped ? (s->status | TUSK_STATUS_CLAMPED)
                                   : (s->status & ~TUSK_STATUS_CLAMPED));
    return TUSK_OK;
}

void tusk_safety_poll(tusk_safety_t *s, uint32_t now_us)
{
    if ((s->status & TUSK_STATUS_ARMED) && !(s->status & TUSK_STATUS_FAILSAFE) &&
        (uint32_t)(now_us - s->last_cmd_us) >= s->cfg.watchdog_us) {
        s->status = (uint16_t)(s->status | TUSK_STATUS_WATCHDOG);
        go_to_trim(s);
    }
}

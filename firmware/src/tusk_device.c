/* Device side of the protocol: see tusk_device.h. */
#include "tusk_device.h"

#include <string.h>

static void send_frame(tusk_device_t *d, const tusk_frame_t *f)
{
    uint8_t wire[TUSK_MAX_WIRE];
    size_t n = tusk_encode_frame(f, wire);
    if (!d->port.write(d->port.ctx, wire, n)) {
        ++d->tx_dropped;
        d->dropped_since_sensor = 1;
    }
}

static void send_error(tusk_device_t *d, tusk_error_code_t code, uint32_t value)
{
    tusk_frame_t f;
    memset(&f, 0, sizeof f);
    f.type = TUSK_ERROR;
    f.as.error.code = (uint16_t)code;
    f.as.error.value = value;
    send_frame(d, &f);
}

static void send_hello(tusk_device_t *d)
{
    tusk_frame_t f;
    memset(&f, 0, sizeof f);
    f.type = TUSK_HELLO;
    tusk_hello_t *h = &f.as.hello;
    h->protocol_version = TUSK_PROTOCOL_VERSION;
    uint32_t wd_ms = d->cfg.safety.watchdog_us / 1000u;
    h->watchdog_ms = (uint16_t)(wd_ms > 0xFFFFu ? 0xFFFFu : wd_ms);
    h->sensor_period_us = d->cfg.sensor_period_us;
    memcpy(h->lower_deg, d->safety.cfg.lower_deg, sizeof h->lower_deg);
    memcpy(h->upper_deg, d->safety.cfg.upper_deg, sizeof h->upper_deg);
    memcpy(h->trim_deg, d->safety.cfg.trim_deg, sizeof h->trim_deg);
    for (unsigned i = 0; d->cfg.firmware_id && i < TUSK_FIRMWARE_ID_LEN; ++i) {
        if ((h->firmware_id[i] = d->cfg.firmware_id[i]) == '\0') {
            break;
        }
    }
    send_frame(d, &f);
}

int tusk_device_init(tusk_device_t *d, const tusk_device_config_t *cfg, const tusk_port_t *port,
                     uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    d->port = *port;
    int rc = tusk_safety_init(&d->safety, &cfg->safety);
    if (cfg->sensor_period_us == 0) {
        rc = -1;
        d->cfg.sensor_period_us = 2500u;
    }
    d->next_due_us = now_us;
    d->port.actuate(d->port.ctx, d->safety.output_deg);
    send_hello(d);
    return rc;
}

/* Age of the sample a command answers; UINT32_MAX for a frame not sent or out of the ring. */
static uint32_t ref_age_us(const tusk_device_t *d, const tusk_command_t *c, uint32_t now_us)
{
    uint32_t back = d->seq - 1u - c->ref_seq; /* 0: the newest frame; wraps for future seqs */
    if (d->seq == 0 || back >= TUSK_REF_RING) {
        return UINT32_MAX;
    }
    return now_us - d->sent_t_us[c->ref_seq % TUSK_REF_RING];
}

static void handle_frame(tusk_device_t *d, const tusk_frame_t *f, uint32_t now_us)
{
    switch (f->type) {
    case TUSK_COMMAND: {
        const tusk_command_t *c = &f->as.command;
        tusk_error_code_t rc = tusk_safety_command(&d->safety, c, now_us, ref_age_us(d, c, now_us));
        if (rc != TUSK_OK) {
            send_error(d, rc, rc == TUSK_ERR_STALE_DATA ? c->ref_seq : c->seq);
        }
        d->port.actuate(d->port.ctx, d->safety.output_deg);
        break;
    }
    case TUSK_HELLO:
        tusk_safety_reset_session(&d->safety);
        d->port.actuate(d->port.ctx, d->safety.output_deg);
        send_hello(d);
        break;
    case TUSK_TIME_SYNC: {
        tusk_frame_t reply = *f;
        reply.as.time_sync.t2_mcu_us = now_us;
        reply.as.time_sync.t3_mcu_us = d->port.micros(d->port.ctx);
        send_frame(d, &reply);
        break;
    }
    default:
        ++d->rx_bad;
        send_error(d, TUSK_ERR_UNEXPECTED, f->type);
        break;
    }
}

static void end_packet(tusk_device_t *d, uint32_t now_us)
{
    if (d->rx_discarded) {
        ++d->rx_bad;
        send_error(d, TUSK_ERR_OVERSIZE, d->rx_discarded);
    } else if (d->rx_len > 0) {
        tusk_frame_t f;
        uint32_t detail;
        tusk_error_code_t rc = tusk_decode_packet(d->rx, d->rx_len, &f, &detail);
        if (rc == TUSK_OK) {
            handle_frame(d, &f, now_us);
        } else {
            ++d->rx_bad;
            send_error(d, rc, detail);
        }
    }
    d->rx_len = 0;
    d->rx_discarded = 0;
}

void tusk_device_rx(tusk_device_t *d, const uint8_t *bytes, size_t n, uint32_t now_us)
{
    for (size_t i = 0; i < n; ++i) {
        if (bytes[i] == 0) {
            end_packet(d, now_us);
        } else if (d->rx_discarded || d->rx_len == sizeof d->rx) {
            /* longer than any valid frame: skip to the next delimiter */
            d->rx_discarded += d->rx_discarded ? 1u : (uint32_t)d->rx_len + 1u;
            d->rx_len = 0;
        } else {
            d->rx[d->rx_len++] = bytes[i];
        }
    }
}

static void send_sensor(tusk_device_t *d, uint32_t now_us)
{
    tusk_frame_t f;
    memset(&f, 0, sizeof f);
    f.type = TUSK_SENSOR;
    tusk_sensor_t *s = &f.as.sensor;
    s->seq = d->seq++;
    s->t_us = now_us;
    d->sent_t_us[s->seq % TUSK_REF_RING] = now_us;
    int fault = d->port.sample(d->port.ctx, d->safety.output_deg, s);
    s->last_cmd_seq = d->safety.have_seq ? d->safety.last_seq : 0u;
    s->status = d->safety.status;
    if (fault) {
        s->status |= TUSK_STATUS_SENSOR_FAULT;
    }
    if (d->dropped_since_sensor) {
        s->status |= TUSK_STATUS_TX_DROPPED;
    }
    s->tx_dropped = d->tx_dropped;
    s->rx_bad = d->rx_bad;
    s->cmd_rejected = d->safety.cmd_rejected;
    d->dropped_since_sensor = 0;
    send_frame(d, &f);
}

void tusk_device_poll(tusk_device_t *d, uint32_t now_us)
{
    tusk_safety_poll(&d->safety, now_us);
    if ((int32_t)(now_us - d->next_due_us) < 0) {
        return;
    }
    d->port.actuate(d->port.ctx, d->safety.output_deg);
    send_sensor(d, now_us);
    /* absolute schedule; after a stall of more than a period, restart it from now */
    d->next_due_us += d->cfg.sensor_period_us;
    if ((int32_t)(now_us - d->next_due_us) >= 0) {
        ++d->overruns;
        d->next_due_us = now_us + d->cfg.sensor_period_us;
    }
}

uint32_t tusk_device_due_in_us(const tusk_device_t *d, uint32_t now_us)
{
    int32_t due = (int32_t)(d->next_due_us - now_us);
    const tusk_safety_t *s = &d->safety;
    if ((s->status & TUSK_STATUS_ARMED) && !(s->status & TUSK_STATUS_FAILSAFE)) {
        int32_t wd = (int32_t)(s->last_cmd_us + s->cfg.watchdog_us - now_us);
        if (wd < due) {
            due = wd;
        }
    }
    return due > 0 ? (uint32_t)due : 0u;
}

/* tusk wire protocol v1: see tusk_protocol.h and docs/protocol.md. */
#include "tusk_protocol.h"

#include <string.h>

uint16_t tusk_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < len; ++i) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (int bit = 0; bit < 8; ++bit) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

size_t tusk_cobs_encode(const uint8_t *in, size_t len, uint8_t *out)
{
    size_t code_at = 0, n = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < len; ++i) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = n++;
            code = 1;
            continue;
        }
        out[n++] = in[i];
        if (++code == 0xFF) {
            /* a full block of 254 data bytes: no implied zero follows it */
            out[code_at] = code;
            code_at = n++;
            code = 1;
        }
    }
    out[code_at] = code;
    return n;
}

int tusk_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap,
                     size_t *out_len)
{
    size_t i = 0, n = 0;
    while (i < len) {
        uint8_t code = in[i];
        if (code == 0 || i + code > len) {
            return -1;
        }
        for (size_t k = 1; k < code; ++k) {
            if (in[i + k] == 0 || n >= out_cap) {
                return -1;
            }
            out[n++] = in[i + k];
        }
        i += code;
        if (code != 0xFF && i < len) {
            if (n >= out_cap) {
                return -1;
            }
            out[n++] = 0;
        }
    }
    *out_len = n;
    return 0;
}

/* Little-endian packing, independent of the host's byte order. */
static uint8_t *put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}

static uint8_t *put_u32(uint8_t *p, uint32_t v)
{
    for (int k = 0; k < 4; ++k) {
        p[k] = (uint8_t)(v >> (8 * k));
    }
    return p + 4;
}

static uint8_t *put_u64(uint8_t *p, uint64_t v)
{
    for (int k = 0; k < 8; ++k) {
        p[k] = (uint8_t)(v >> (8 * k));
    }
    return p + 8;
}

static uint8_t *put_f32s(uint8_t *p, const float *v, size_t count)
{
    for (size_t i = 0; i < count; ++i) {
        uint32_t bits;
        memcpy(&bits, &v[i], sizeof bits);
        p = put_u32(p, bits);
    }
    return p;
}

static uint16_t get_u16(const uint8_t **p)
{
    uint16_t v = (uint16_t)((*p)[0] | ((uint16_t)(*p)[1] << 8));
    *p += 2;
    return v;
}

static uint32_t get_u32(const uint8_t **p)
{
    uint32_t v = 0;
    for (int k = 0; k < 4; ++k) {
        v |= (uint32_t)(*p)[k] << (8 * k);
    }
    *p += 4;
    return v;
}

static uint64_t get_u64(const uint8_t **p)
{
    uint64_t v = 0;
    for (int k = 0; k < 8; ++k) {
        v |= (uint64_t)(*p)[k] << (8 * k);
    }
    *p += 8;
    return v;
}

static void get_f32s(const uint8_t **p, float *v, size_t count)
{
    for (size_t i = 0; i < count; ++i) {
        uint32_t bits = get_u32(p);
        memcpy(&v[i], &bits, sizeof bits);
    }
}

static size_t payload_size(uint8_t type)
{
    switch (type) {
    case TUSK_HELLO: return TUSK_HELLO_PAYLOAD;
    case TUSK_SENSOR: return TUSK_SENSOR_PAYLOAD;
    case TUSK_COMMAND: return TUSK_COMMAND_PAYLOAD;
    case TUSK_TIME_SYNC: return TUSK_TIME_SYNC_PAYLOAD;
    case TUSK_ERROR: return TUSK_ERROR_PAYLOAD;
    default: return 0;
    }
}

static uint8_t *pack_payload(const tusk_frame_t *f, uint8_t *p)
{
    switch (f->type) {
    case TUSK_HELLO: {
        const tusk_hello_t *h = &f->as.hello;
        p = put_u16(p, h->protocol_version);
        p = put_u16(p, h->watchdog_ms);
        p = put_u32(p, h->sensor_period_us);
        p = put_f32s(p, h->lower_deg, TUSK_N_SERVO);
        p = put_f32s(p, h->upper_deg, TUSK_N_SERVO);
        p = put_f32s(p, h->trim_deg, TUSK_N_SERVO);
        memcpy(p, h->firmware_id, TUSK_FIRMWARE_ID_LEN);
        return p + TUSK_FIRMWARE_ID_LEN;
    }
    case TUSK_SENSOR: {
        const tusk_sensor_t *s = &f->as.sensor;
        p = put_u32(p, s->seq);
        p = put_u32(p, s->t_us);
        p = put_f32s(p, s->probe_pa, TUSK_N_PROBE);
        p = put_f32s(p, s->tap_pa, TUSK_N_TAP);
        p = put_f32s(p, s->servo_deg, TUSK_N_SERVO);
        p = put_u32(p, s->last_cmd_seq);
        p = put_u16(p, s->status);
        p = put_u16(p, s->tx_dropped);
        p = put_u16(p, s->rx_bad);
        return put_u16(p, s->cmd_rejected);
    }
    case TUSK_COMMAND: {
        const tusk_command_t *c = &f->as.command;
        p = put_u32(p, c->seq);
        p = put_u32(p, c->ref_seq);
        p = put_f32s(p, c->u_deg, TUSK_N_SERVO);
        *p = c->flags;
        return p + 1;
    }
    case TUSK_TIME_SYNC: {
        const tusk_time_sync_t *t = &f->as.time_sync;
        p = put_u32(p, t->sync_id);
        p = put_u64(p, t->t1_host_us);
        p = put_u32(p, t->t2_mcu_us);
        return put_u32(p, t->t3_mcu_us);
    }
    case TUSK_ERROR:
        p = put_u16(p, f->as.error.code);
        return put_u32(p, f->as.error.value);
    default:
        return p;
    }
}

static void unpack_payload(const uint8_t *p, tusk_frame_t *f)
{
    switch (f->type) {
    case TUSK_HELLO: {
        tusk_hello_t *h = &f->as.hello;
        h->protocol_version = get_u16(&p);
        h->watchdog_ms = get_u16(&p);
        h->sensor_period_us = get_u32(&p);
        get_f32s(&p, h->lower_deg, TUSK_N_SERVO);
        get_f32s(&p, h->upper_deg, TUSK_N_SERVO);
        get_f32s(&p, h->trim_deg, TUSK_N_SERVO);
        memcpy(h->firmware_id, p, TUSK_FIRMWARE_ID_LEN);
        break;
    }
    case TUSK_SENSOR: {
        tusk_sensor_t *s = &f->as.sensor;
        s->seq = get_u32(&p);
        s->t_us = get_u32(&p);
        get_f32s(&p, s->probe_pa, TUSK_N_PROBE);
        get_f32s(&p, s->tap_pa, TUSK_N_TAP);
        get_f32s(&p, s->servo_deg, TUSK_N_SERVO);
        s->last_cmd_seq = get_u32(&p);
        s->status = get_u16(&p);
        s->tx_dropped = get_u16(&p);
        s->rx_bad = get_u16(&p);
        s->cmd_rejected = get_u16(&p);
        break;
    }
    case TUSK_COMMAND: {
        tusk_command_t *c = &f->as.command;
        c->seq = get_u32(&p);
        c->ref_seq = get_u32(&p);
        get_f32s(&p, c->u_deg, TUSK_N_SERVO);
        c->flags = *p;
        break;
    }
    case TUSK_TIME_SYNC: {
        tusk_time_sync_t *t = &f->as.time_sync;
        t->sync_id = get_u32(&p);
        t->t1_host_us = get_u64(&p);
        t->t2_mcu_us = get_u32(&p);
        t->t3_mcu_us = get_u32(&p);
        break;
    }
    case TUSK_ERROR:
        f->as.error.code = get_u16(&p);
        f->as.error.value = get_u32(&p);
        break;
    default:
        break;
    }
}

size_t tusk_encode_frame(const tusk_frame_t *frame, uint8_t *out)
{
    uint8_t body[TUSK_MAX_BODY];
    body[0] = (uint8_t)TUSK_PROTOCOL_VERSION;
    body[1] = frame->type;
    uint8_t *end = pack_payload(frame, body + 2);
    size_t len = (size_t)(end - body);
    end = put_u16(end, tusk_crc16(body, len));
    size_t n = tusk_cobs_encode(body, (size_t)(end - body), out);
    out[n] = 0;
    return n + 1;
}

tusk_error_code_t tusk_decode_packet(const uint8_t *packet, size_t len, tusk_frame_t *frame,
                                     uint32_t *detail)
{
    uint8_t body[TUSK_MAX_BODY];
    size_t n = 0;
    *detail = (uint32_t)len;
    if (tusk_cobs_decode(packet, len, body, sizeof body, &n) != 0) {
        return TUSK_ERR_COBS;
    }
    *detail = (uint32_t)n;
    if (n < 4) {
        return TUSK_ERR_LENGTH;
    }
    const uint8_t *crc_at = body + n - 2;
    uint16_t crc = get_u16(&crc_at);
    if (tusk_crc16(body, n - 2) != crc) {
        *detail = crc;
        return TUSK_ERR_CRC;
    }
    if (body[0] != TUSK_PROTOCOL_VERSION) {
        *detail = body[0];
        return TUSK_ERR_VERSION;
    }
    size_t size = payload_size(body[1]);
    if (size == 0) {
        *detail = body[1];
        return TUSK_ERR_TYPE;
    }
    if (n != size + 4) {
        *detail = (uint32_t)n;
        return TUSK_ERR_LENGTH;
    }
    memset(frame, 0, sizeof *frame);
    frame->type = body[1];
    unpack_payload(body + 2, frame);
    *detail = 0;
    return TUSK_OK;
}

/* Conformance driver: runs the firmware's protocol and safety code on lines from stdin, so the
 * tests can hold the C and Python implementations to the same vectors (firmware/vectors/).
 *
 *   check crc          hex bytes            -> CRC-16/CCITT-FALSE, 4 hex digits
 *   check cobs-encode  hex bytes            -> hex COBS encoding (no delimiter)
 *   check cobs-decode  hex COBS             -> hex bytes, or "error"
 *   check decode       hex packet           -> one JSON object: the frame, or {"error": code}
 *   check encode       TYPE fields...       -> hex wire bytes (COBS + delimiter)
 *   check safety       safety events...     -> one state line per event
 *
 * encode lines: "hello PV WD_MS PERIOD_US L0..L3 U0..U3 T0..T3 ID", "sensor SEQ T_US P0..P9
 * S0..S6 SERVO0..3 LAST STATUS TXD RXBAD REJ", "command SEQ REF_SEQ U0..U3 FLAGS", "time_sync
 * ID T1 T2 T3", "error CODE VALUE".
 * safety lines: "init WD_US L0..L3 U0..U3 T0..T3", "cmd T_US SEQ FLAGS REF_AGE_US U0..U3",
 * "poll T_US",
 * "hello T_US"; each prints "RC STATUS HAVE_SEQ LAST_SEQ REJECTED O0 O1 O2 O3".
 */
#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../src/tusk_protocol.h"
#include "../src/tusk_safety.h"

#define LINE_MAX_LEN 8192

static size_t parse_hex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    while (*s && n < cap) {
        while (*s && isspace((unsigned char)*s)) ++s;
        if (!s[0] || !s[1]) break;
        char byte[3] = {s[0], s[1], 0};
        out[n++] = (uint8_t)strtoul(byte, NULL, 16);
        s += 2;
    }
    return n;
}

static void print_hex(const uint8_t *b, size_t n)
{
    for (size_t i = 0; i < n; ++i) printf("%02x", b[i]);
    printf("\n");
}

static void print_float(float v)
{
    if (isnan(v)) printf("NaN");
    else if (isinf(v)) printf(v > 0 ? "Infinity" : "-Infinity");
    else printf("%.9g", (double)v);
}

static void print_floats(const char *name, const float *v, size_t n)
{
    printf(",\"%s\":[", name);
    for (size_t i = 0; i < n; ++i) {
        if (i) printf(",");
        print_float(v[i]);
    }
    printf("]");
}

static void print_frame(const tusk_frame_t *f)
{
    switch (f->type) {
    case TUSK_HELLO: {
        const tusk_hello_t *h = &f->as.hello;
        char id[TUSK_FIRMWARE_ID_LEN + 1] = {0};
        memcpy(id, h->firmware_id, TUSK_FIRMWARE_ID_LEN);
        printf("{\"type\":\"hello\",\"protocol_version\":%u,\"watchdog_ms\":%u,"
               "\"sensor_period_us\":%lu", h->protocol_version, h->watchdog_ms,
               (unsigned long)h->sensor_period_us);
        print_floats("lower_deg", h->lower_deg, TUSK_N_SERVO);
        print_floats("upper_deg", h->upper_deg, TUSK_N_SERVO);
        print_floats("trim_deg", h->trim_deg, TUSK_N_SERVO);
        printf(",\"firmware_id\":\"%s\"}\n", id); /* the vectors use plain ASCII ids */
        break;
    }
    case TUSK_SENSOR: {
        const tusk_sensor_t *s = &f->as.sensor;
        printf("{\"type\":\"sensor\",\"seq\":%lu,\"t_us\":%lu", (unsigned long)s->seq,
               (unsigned long)s->t_us);
        print_floats("probe_pa", s->probe_pa, TUSK_N_PROBE);
        print_floats("tap_pa", s->tap_pa, TUSK_N_TAP);
        print_floats("servo_deg", s->servo_deg, TUSK_N_SERVO);
        printf(",\"last_cmd_seq\":%lu,\"status\":%u,\"tx_dropped\":%u,\"rx_bad\":%u,"
               "\"cmd_rejected\":%u}\n", (unsigned long)s->last_cmd_seq, s->status,
               s->tx_dropped, s->rx_bad, s->cmd_rejected);
        break;
    }
    case TUSK_COMMAND:
        printf("{\"type\":\"command\",\"seq\":%lu,\"ref_seq\":%lu",
               (unsigned long)f->as.command.seq, (unsigned long)f->as.command.ref_seq);
        print_floats("u_deg", f->as.command.u_deg, TUSK_N_SERVO);
        printf(",\"flags\":%u}\n", f->as.command.flags);
        break;
    case TUSK_TIME_SYNC:
        printf("{\"type\":\"time_sync\",\"sync_id\":%lu,\"t1_host_us\":%llu,\"t2_mcu_us\":%lu,"
               "\"t3_mcu_us\":%lu}\n", (unsigned long)f->as.time_sync.sync_id,
               (unsigned long long)f->as.time_sync.t1_host_us,
               (unsigned long)f->as.time_sync.t2_mcu_us,
               (unsigned long)f->as.time_sync.t3_mcu_us);
        break;
    case TUSK_ERROR:
        printf("{\"type\":\"error\",\"code\":%u,\"value\":%lu}\n", f->as.error.code,
               (unsigned long)f->as.error.value);
        break;
    default:
        printf("{\"error\":-1}\n");
    }
}

/* whitespace-separated tokens of one line */
typedef struct {
    char *tok[64];
    int n;
    int at;
} tokens_t;

static void split(char *line, tokens_t *t)
{
    t->n = t->at = 0;
    for (char *p = strtok(line, " \t\r\n"); p && t->n < 64; p = strtok(NULL, " \t\r\n")) {
        t->tok[t->n++] = p;
    }
}

static const char *next(tokens_t *t)
{
    if (t->at >= t->n) {
        fprintf(stderr, "check: line has too few fields\n");
        exit(2);
    }
    return t->tok[t->at++];
}

static unsigned long long next_u(tokens_t *t) { return strtoull(next(t), NULL, 10); }

static void next_floats(tokens_t *t, float *v, size_t n)
{
    for (size_t i = 0; i < n; ++i) v[i] = strtof(next(t), NULL);
}

static void encode_line(tokens_t *t)
{
    tusk_frame_t f;
    memset(&f, 0, sizeof f);
    const char *type = next(t);
    if (!strcmp(type, "hello")) {
        tusk_hello_t *h = &f.as.hello;
        f.type = TUSK_HELLO;
        h->protocol_version = (uint16_t)next_u(t);
        h->watchdog_ms = (uint16_t)next_u(t);
        h->sensor_period_us = (uint32_t)next_u(t);
        next_floats(t, h->lower_deg, TUSK_N_SERVO);
        next_floats(t, h->upper_deg, TUSK_N_SERVO);
        next_floats(t, h->trim_deg, TUSK_N_SERVO);
        const char *id = next(t);
        size_t len = strlen(id);
        memcpy(h->firmware_id, id, len < TUSK_FIRMWARE_ID_LEN ? len : TUSK_FIRMWARE_ID_LEN);
    } else if (!strcmp(type, "sensor")) {
        tusk_sensor_t *s = &f.as.sensor;
        f.type = TUSK_SENSOR;
        s->seq = (uint32_t)next_u(t);
        s->t_us = (uint32_t)next_u(t);
        next_floats(t, s->probe_pa, TUSK_N_PROBE);
        next_floats(t, s->tap_pa, TUSK_N_TAP);
        next_floats(t, s->servo_deg, TUSK_N_SERVO);
        s->last_cmd_seq = (uint32_t)next_u(t);
        s->status = (uint16_t)next_u(t);
        s->tx_dropped = (uint16_t)next_u(t);
        s->rx_bad = (uint16_t)next_u(t);
        s->cmd_rejected = (uint16_t)next_u(t);
    } else if (!strcmp(type, "command")) {
        f.type = TUSK_COMMAND;
        f.as.command.seq = (uint32_t)next_u(t);
        f.as.command.ref_seq = (uint32_t)next_u(t);
        next_floats(t, f.as.command.u_deg, TUSK_N_SERVO);
        f.as.command.flags = (uint8_t)next_u(t);
    } else if (!strcmp(type, "time_sync")) {
        f.type = TUSK_TIME_SYNC;
        f.as.time_sync.sync_id = (uint32_t)next_u(t);
        f.as.time_sync.t1_host_us = next_u(t);
        f.as.time_sync.t2_mcu_us = (uint32_t)next_u(t);
        f.as.time_sync.t3_mcu_us = (uint32_t)next_u(t);
    } else if (!strcmp(type, "error")) {
        f.type = TUSK_ERROR;
        f.as.error.code = (uint16_t)next_u(t);
        f.as.error.value = (uint32_t)next_u(t);
    } else {
        fprintf(stderr, "check: unknown frame type '%s'\n", type);
        exit(2);
    }
    uint8_t wire[TUSK_MAX_WIRE];
    print_hex(wire, tusk_encode_frame(&f, wire));
}

static void safety_line(tokens_t *t, tusk_safety_t *s)
{
    const char *ev = next(t);
    int rc = 0;
    if (!strcmp(ev, "init")) {
        tusk_safety_config_t cfg;
        cfg.watchdog_us = (uint32_t)next_u(t);
        next_floats(t, cfg.lower_deg, TUSK_N_SERVO);
        next_floats(t, cfg.upper_deg, TUSK_N_SERVO);
        next_floats(t, cfg.trim_deg, TUSK_N_SERVO);
        rc = tusk_safety_init(s, &cfg);
    } else if (!strcmp(ev, "cmd")) {
        tusk_command_t c;
        uint32_t now = (uint32_t)next_u(t);
        c.seq = (uint32_t)next_u(t);
        c.ref_seq = 0;
        c.flags = (uint8_t)next_u(t);
        uint32_t age = (uint32_t)next_u(t);
        next_floats(t, c.u_deg, TUSK_N_SERVO);
        rc = (int)tusk_safety_command(s, &c, now, age);
    } else if (!strcmp(ev, "poll")) {
        tusk_safety_poll(s, (uint32_t)next_u(t));
    } else if (!strcmp(ev, "hello")) {
        (void)next_u(t);
        tusk_safety_reset_session(s);
    } else {
        fprintf(stderr, "check: unknown safety event '%s'\n", ev);
        exit(2);
    }
    printf("%d %u %u %lu %u", rc, s->status, s->have_seq, (unsigned long)s->last_seq,
           s->cmd_rejected);
    for (unsigned i = 0; i < TUSK_N_SERVO; ++i) {
        printf(" ");
        print_float(s->output_deg[i]);
    }
    printf("\n");
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: check crc|cobs-encode|cobs-decode|decode|encode|safety\n");
        return 2;
    }
    const char *mode = argv[1];
    static char line[LINE_MAX_LEN];
    static uint8_t buf[LINE_MAX_LEN], out[LINE_MAX_LEN];
    tusk_safety_t safety;
    memset(&safety, 0, sizeof safety);
    while (fgets(line, sizeof line, stdin)) {
        tokens_t t;
        if (!strcmp(mode, "encode") || !strcmp(mode, "safety")) {
            split(line, &t);
            if (t.n == 0) continue;
            if (mode[0] == 'e') encode_line(&t);
            else safety_line(&t, &safety);
            continue;
        }
        size_t n = parse_hex(line, buf, sizeof buf);
        if (!strcmp(mode, "crc")) {
            printf("%04x\n", tusk_crc16(buf, n));
        } else if (!strcmp(mode, "cobs-encode")) {
            print_hex(out, tusk_cobs_encode(buf, n, out));
        } else if (!strcmp(mode, "cobs-decode")) {
            size_t m = 0;
            if (tusk_cobs_decode(buf, n, out, sizeof out, &m) != 0) printf("error\n");
            else print_hex(out, m);
        } else if (!strcmp(mode, "decode")) {
            tusk_frame_t f;
            uint32_t detail;
            tusk_error_code_t rc = tusk_decode_packet(buf, n, &f, &detail);
            if (rc != TUSK_OK) printf("{\"error\":%d}\n", (int)rc);
            else print_frame(&f);
        } else {
            fprintf(stderr, "check: unknown mode '%s'\n", mode);
            return 2;
        }
        fflush(stdout);
    }
    return 0;
}

/* tusk wire protocol, version 1: framing (COBS, 0x00 delimiter), CRC-16/CCITT-FALSE and the
 * packed little-endian frame layouts. Portable C99: no allocation, no I/O, no floating-point
 * formatting; the same file builds for the Teensy 4.1 and for the host tests.
 *
 * The specification is docs/protocol.md; the Python twin is tusk/io/protocol.py. Both are
 * checked against the shared vectors in firmware/vectors/.
 */
#ifndef TUSK_PROTOCOL_H
#define TUSK_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define TUSK_PROTOCOL_VERSION 1u

/* Body = version (u8) + type (u8) + payload + CRC (u16 LE). The largest body is the sensor
 * frame's 108 bytes; 128 leaves room and keeps every body below one 254-byte COBS block. */
#define TUSK_MAX_BODY 128u
/* COBS adds one byte per started 254-byte block, plus the 0x00 delimiter. */
#define TUSK_MAX_WIRE (TUSK_MAX_BODY + TUSK_MAX_BODY / 254u + 2u)

#define TUSK_N_PROBE 10u
#define TUSK_N_TAP 7u
#define TUSK_N_SERVO 4u
#define TUSK_FIRMWARE_ID_LEN 16u

typedef enum {
    TUSK_HELLO = 1,
    TUSK_SENSOR = 2,
    TUSK_COMMAND = 3,
    TUSK_TIME_SYNC = 4,
    TUSK_ERROR = 5
} tusk_frame_type_t;

/* Payload sizes in bytes (the body adds 4: version, type, CRC). */
#define TUSK_HELLO_PAYLOAD 72u
#define TUSK_SENSOR_PAYLOAD 104u
#define TUSK_COMMAND_PAYLOAD 25u
#define TUSK_TIME_SYNC_PAYLOAD 20u
#define TUSK_ERROR_PAYLOAD 6u

/* Status flags of the sensor frame. */
#define TUSK_STATUS_ARMED 0x0001u        /* the host armed this session and has not disarmed */
#define TUSK_STATUS_FAILSAFE 0x0002u     /* servos held at trim; only an ARM command clears it */
#define TUSK_STATUS_WATCHDOG 0x0004u     /* failsafe was entered by the command watchdog */
#define TUSK_STATUS_CLAMPED 0x0008u      /* the last applied command was clamped to the limits */
#define TUSK_STATUS_SENSOR_FAULT 0x0010u /* a sensor read failed in this sample */
#define TUSK_STATUS_TX_DROPPED 0x0020u   /* frames were dropped since the previous sensor frame */

/* Command flags. */
#define TUSK_CMD_ARM 0x01u    /* arm (or re-arm after failsafe) and apply this command */
#define TUSK_CMD_DISARM 0x02u /* go to trim and disarm */

/* Error codes (error frame). */
typedef enum {
    TUSK_OK = 0,
    TUSK_ERR_CRC = 1,          /* value: received CRC */
    TUSK_ERR_COBS = 2,         /* value: packet length */
    TUSK_ERR_LENGTH = 3,       /* value: body length */
    TUSK_ERR_VERSION = 4,      /* value: version byte */
    TUSK_ERR_TYPE = 5,         /* value: type byte */
    TUSK_ERR_STALE_SEQ = 6,    /* value: rejected command seq */
    TUSK_ERR_BAD_VALUE = 7,    /* value: rejected command seq (non-finite or ARM with DISARM) */
    TUSK_ERR_OVERSIZE = 8,     /* value: bytes discarded before the next delimiter */
    TUSK_ERR_UNEXPECTED = 9,   /* value: type of a frame the receiver does not accept */
    TUSK_ERR_STALE_DATA = 10   /* value: ref_seq of a command answering a sample older than
                                  the watchdog time (or one never sent) */
} tusk_error_code_t;

typedef struct {
    uint16_t protocol_version;
    uint16_t watchdog_ms;
    uint32_t sensor_period_us;
    float lower_deg[TUSK_N_SERVO];
    float upper_deg[TUSK_N_SERVO];
    float trim_deg[TUSK_N_SERVO];
    char firmware_id[TUSK_FIRMWARE_ID_LEN]; /* ASCII, NUL-padded, not necessarily terminated */
} tusk_hello_t;

typedef struct {
    uint32_t seq;
    uint32_t t_us; /* MCU clock at the sample, wraps every 2^32 us (71.6 min) */
    float probe_pa[TUSK_N_PROBE]; /* probe0_p1..p5, probe1_p1..p5 */
    float tap_pa[TUSK_N_TAP];     /* ps0..ps6 */
    float servo_deg[TUSK_N_SERVO]; /* applied: la, ra, el, ru */
    uint32_t last_cmd_seq;         /* 0: none accepted in this session */
    uint16_t status;
    uint16_t tx_dropped;   /* frames the MCU dropped because the host was not reading (wraps) */
    uint16_t rx_bad;       /* packets the MCU rejected as corrupt (wraps) */
    uint16_t cmd_rejected; /* commands rejected as stale, duplicate or invalid (wraps) */
} tusk_sensor_t;

typedef struct {
    uint32_t seq;
    uint32_t ref_seq; /* seq of the sensor frame this command was computed from */
    float u_deg[TUSK_N_SERVO];
    uint8_t flags;
} tusk_command_t;

typedef struct {
    uint32_t sync_id;
    uint64_t t1_host_us; /* host clock when the request left */
    uint32_t t2_mcu_us;  /* MCU clock when the request arrived (0 in the request) */
    uint32_t t3_mcu_us;  /* MCU clock when the reply left (0 in the request) */
} tusk_time_sync_t;

typedef struct {
    uint16_t code;
    uint32_t value;
} tusk_error_t;

typedef struct {
    uint8_t type;
    union {
        tusk_hello_t hello;
        tusk_sensor_t sensor;
        tusk_command_t command;
        tusk_time_sync_t time_sync;
        tusk_error_t error;
    } as;
} tusk_frame_t;

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor ("123456789" ->
 * 0x29B1). */
uint16_t tusk_crc16(const uint8_t *data, size_t len);

/* COBS. encode writes at most len + len / 254 + 1 bytes and no delimiter and returns the
 * length. decode accepts both encodings of a trailing 254-byte run; it returns 0 and sets
 * *out_len, or -1 on a zero byte in the input, a block past the end or an output longer than
 * out_cap. */
size_t tusk_cobs_encode(const uint8_t *in, size_t len, uint8_t *out);
int tusk_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap,
                     size_t *out_len);

/* Frame to wire bytes (COBS + trailing 0x00) in out[TUSK_MAX_WIRE]; returns the length. */
size_t tusk_encode_frame(const tusk_frame_t *frame, uint8_t *out);

/* One packet (the bytes between two delimiters, without them) to a frame. Returns TUSK_OK or
 * an error code; *detail gets the error frame's value. */
tusk_error_code_t tusk_decode_packet(const uint8_t *packet, size_t len, tusk_frame_t *frame,
                                     uint32_t *detail);

#ifdef __cplusplus
}
#endif

#endif /* TUSK_PROTOCOL_H */

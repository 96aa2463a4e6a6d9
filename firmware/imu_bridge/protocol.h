/* Wire protocol version 1 (firmware/PROTOCOL.md): CRC-16/CCITT-FALSE, COBS framing, packet
 * builders for SAMPLE / INFO / TEXT, the host-command parser and the report's text line.
 *
 * Plain C with no Arduino dependency, so the same file builds for the AVR and for the host tests
 * (firmware/tests/protocol_host_test.c). Every builder writes the packet at buf[1..n] and COBS-
 * encodes it in place: the result buf[0..n+1] is exactly the bytes to send, delimiter included.
 */
#ifndef IMU_BRIDGE_PROTOCOL_H
#define IMU_BRIDGE_PROTOCOL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PROTO_VERSION 1

/* Packet types (PROTOCOL.md 1.4). */
#define PROTO_TYPE_SAMPLE 0x01
#define PROTO_TYPE_INFO 0x02
#define PROTO_TYPE_TEXT 0x03
#define PROTO_CMD_SET_RATE 0x81
#define PROTO_CMD_SET_RANGES 0x82
#define PROTO_CMD_REQUEST_INFO 0x83
#define PROTO_CMD_SET_FORMAT 0x84

/* SAMPLE mag_status bits (MagStatus in bridge/records.py). */
#define PROTO_MAG_NEW 0x01
#define PROTO_MAG_OVERRUN 0x02
#define PROTO_MAG_OVERFLOW 0x04
#define PROTO_MAG_ERROR 0x08

#define PROTO_HEADER_BYTES 3 /* type u8, seq u16 */
#define PROTO_CRC_BYTES 2
#define PROTO_MAX_PACKET_BYTES 254
#define PROTO_SAMPLE_PAYLOAD 25
#define PROTO_INFO_PAYLOAD 16
#define PROTO_TEXT_MAX_CHARS 200
/* Wire bytes (COBS code + packet + 0x00 delimiter) of the fixed-size packets. */
#define PROTO_WIRE_BYTES(payload) ((payload) + PROTO_HEADER_BYTES + PROTO_CRC_BYTES + 2)
#define PROTO_SAMPLE_WIRE_BYTES PROTO_WIRE_BYTES(PROTO_SAMPLE_PAYLOAD) /* 32 */
#define PROTO_INFO_WIRE_BYTES PROTO_WIRE_BYTES(PROTO_INFO_PAYLOAD)     /* 23 */

/* Host command value limits (PROTOCOL.md SET_RATE / SET_RANGES). */
#define PROTO_RATE_MIN_HZ 10
#define PROTO_RATE_MAX_HZ 1000
#define PROTO_FS_CODE_MAX 3
#define PROTO_DLPF_MIN 1
#define PROTO_DLPF_MAX 6

/* Text line: 9 values of at most 6 characters, 8 separators and '\n'. */
#define PROTO_TEXT_LINE_MAX 63

typedef struct {
    uint32_t time_us; /* micros() at data-ready */
    int16_t accel[3]; /* MPU-9250 counts and axes */
    int16_t temperature;
    int16_t gyro[3];
    uint8_t mag_status; /* PROTO_MAG_* bits */
    int16_t mag[3];     /* AK8963 counts and axes */
} proto_sample_t;

typedef struct {
    uint8_t fw_version[3]; /* major, minor, patch */
    uint8_t who_am_i;
    uint8_t ak8963_wia;
    uint8_t asa[3];
    uint8_t gyro_fs_code;
    uint8_t accel_fs_code;
    uint8_t dlpf_cfg;
    uint16_t rate_hz;
    uint8_t mag_mode;
    uint8_t flags;
} proto_info_t;

/* Why a host frame was rejected; the names are the vectors' `error` values. */
typedef enum {
    PROTO_OK = 0,
    PROTO_ERR_COBS,   /* malformed COBS */
    PROTO_ERR_LENGTH, /* packet too short or too long, or wrong payload length for the type */
    PROTO_ERR_CRC,    /* CRC mismatch */
    PROTO_ERR_TYPE,   /* not a host-to-firmware packet type */
    PROTO_ERR_VALUE   /* a field outside its domain (SET_FORMAT other than 0/1) */
} proto_error_t;

typedef struct {
    uint8_t type; /* PROTO_CMD_* */
    uint16_t seq;
    uint16_t rate_hz;      /* SET_RATE */
    uint8_t gyro_fs_code;  /* SET_RANGES */
    uint8_t accel_fs_code; /* SET_RANGES */
    uint8_t dlpf_cfg;      /* SET_RANGES */
    uint8_t text_format;   /* SET_FORMAT: 0 binary, 1 text */
} proto_command_t;

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection). */
uint16_t proto_crc16(const uint8_t *p, uint16_t n);

/* COBS-encode the packet at buf[1..n] (n <= 254) in place: writes buf[0] (first code), replaces
 * each 0x00 of the packet by the next block's code, and puts the 0x00 delimiter at buf[n + 1].
 * buf needs n + 2 bytes. Returns the wire length n + 2 (256 for a 254-byte packet). */
uint16_t proto_cobs_encode_in_place(uint8_t *buf, uint8_t n);

/* COBS-decode a frame of n bytes (delimiter not included) into dst, which may be src itself
 * (the output never runs ahead of the input). Returns the decoded length or -1 if malformed. */
int16_t proto_cobs_decode(const uint8_t *src, uint16_t n, uint8_t *dst);

/* Packet builders: buf must hold the returned wire length (PROTO_*_WIRE_BYTES; for TEXT,
 * max_chars + 8). Return the number of bytes to send, delimiter included. */
uint8_t proto_build_sample(uint8_t *buf, uint16_t seq, const proto_sample_t *s);
uint8_t proto_build_info(uint8_t *buf, uint16_t seq, const proto_info_t *info);
/* TEXT of `len` bytes of UTF-8, truncated to at most max_chars (and never past 200) at a UTF-8
 * character boundary. */
uint8_t proto_build_text(uint8_t *buf, uint16_t seq, uint8_t severity, const char *text,
                         uint8_t len, uint8_t max_chars);

/* Parse one host frame (the bytes between two 0x00 delimiters; decoded in place, so `frame` is
 * overwritten). Checks COBS, packet length, CRC, type, payload length and values, in that
 * order. On PROTO_OK fills *cmd. On PROTO_ERR_TYPE *bad_type gets the packet's type byte. */
proto_error_t proto_parse_command(uint8_t *frame, uint16_t n, proto_command_t *cmd,
                                  uint8_t *bad_type);

/* Receiver for host frames: collects bytes up to each 0x00 delimiter in a buffer big enough
 * for every command (the longest is 10 bytes on the wire); a longer frame is dropped up to the
 * next 0x00. Empty frames (0x00 0x00) are ignored. */
#define PROTO_RX_BUFFER_BYTES 16

typedef struct {
    uint8_t buf[PROTO_RX_BUFFER_BYTES];
    uint8_t len;
    uint8_t overflow;
} proto_rx_t;

typedef enum {
    PROTO_RX_PENDING = 0, /* no complete frame yet */
    PROTO_RX_COMMAND,     /* *cmd holds a valid command */
    PROTO_RX_INVALID,     /* a frame failed a check: *err (and *bad_type for PROTO_ERR_TYPE) */
    PROTO_RX_TOO_LONG     /* a frame longer than the buffer was dropped */
} proto_rx_status_t;

void proto_rx_init(proto_rx_t *rx);
proto_rx_status_t proto_rx_feed(proto_rx_t *rx, uint8_t byte, proto_command_t *cmd,
                                proto_error_t *err, uint8_t *bad_type);

/* SET_RATE: accepted range, the SMPLRT_DIV for a rate (round(1000 / rate) - 1, halves rounded
 * up) and the rate a divider produces (1000 / (1 + div), rounded down). */
uint8_t proto_rate_valid(uint16_t rate_hz);
uint8_t proto_rate_divider(uint16_t rate_hz);
uint16_t proto_rate_from_divider(uint8_t smplrt_div);
/* SET_RANGES: gyro and accel codes 0..3, DLPF_CFG 1..6. */
uint8_t proto_ranges_valid(uint8_t gyro_fs_code, uint8_t accel_fs_code, uint8_t dlpf_cfg);

/* Write v in decimal (optional '-') at dst; returns the number of characters (no terminator). */
uint8_t proto_put_int(char *dst, int32_t v);
/* Write v as two lowercase hex digits; returns 2. */
uint8_t proto_put_hex8(char *dst, uint8_t v);
/* The report's line "ax ay az;gx gy gz;mx my mz\n" (dst holds PROTO_TEXT_LINE_MAX bytes);
 * returns its length. */
uint8_t proto_format_text_line(char *dst, const int16_t accel[3], const int16_t gyro[3],
                               const int16_t mag[3]);

#ifdef __cplusplus
}
#endif

#endif /* IMU_BRIDGE_PROTOCOL_H */

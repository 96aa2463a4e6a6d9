/* Wire protocol version 1: see protocol.h and firmware/PROTOCOL.md. */
#include "protocol.h"

#ifdef __AVR__
#include <util/crc16.h>
#endif

uint16_t proto_crc16(const uint8_t *p, uint16_t n)
{
    uint16_t crc = 0xFFFF;
#ifdef __AVR__
    /* avr-libc's xmodem update is the non-reflected 0x1021 CRC (not _crc_ccitt_update). */
    while (n--) crc = _crc_xmodem_update(crc, *p++);
#else
    while (n--) {
        crc ^= (uint16_t)((uint16_t)(*p++) << 8);
        for (uint8_t b = 0; b < 8; b++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
#endif
    return crc;
}

uint16_t proto_cobs_encode_in_place(uint8_t *buf, uint8_t n)
{
    /* Packet byte i sits at buf[i + 1], which is where COBS puts it: only the zeros change.
     * code_at is the index of the current block's code byte (buf[0] or a former 0x00). */
    uint8_t code_at = 0;
    uint8_t code = 1;
    for (uint8_t i = 1; i <= n; i++) {
        if (buf[i] == 0) {
            buf[code_at] = code;
            code_at = i;
            code = 1;
        } else {
            code++;
        }
    }
    buf[code_at] = code;
    buf[n + 1] = 0;
    return (uint16_t)(n + 2);
}

int16_t proto_cobs_decode(const uint8_t *src, uint16_t n, uint8_t *dst)
{
    uint16_t i = 0;
    uint16_t out = 0;
    if (n == 0) return -1;
    while (i < n) {
        uint8_t code = src[i++];
        if (code == 0 || i + code - 1 > n) return -1; /* a 0x00 inside, or truncated */
        for (uint8_t k = 1; k < code; k++) dst[out++] = src[i++];
        if (code != 0xFF && i < n) dst[out++] = 0;
    }
    return (int16_t)out;
}

static uint8_t put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    return 2;
}

/* Header at buf[1..3]; the payload follows at buf[4]. */
static void put_header(uint8_t *buf, uint8_t type, uint16_t seq)
{
    buf[1] = type;
    put_u16(buf + 2, seq);
}

/* Append the CRC over the n packet bytes at buf[1..n] and encode; returns the wire length. */
static uint8_t finish(uint8_t *buf, uint8_t n)
{
    uint16_t crc = proto_crc16(buf + 1, n);
    put_u16(buf + 1 + n, crc);
    return (uint8_t)proto_cobs_encode_in_place(buf, (uint8_t)(n + PROTO_CRC_BYTES));
}

uint8_t proto_build_sample(uint8_t *buf, uint16_t seq, const proto_sample_t *s)
{
    uint8_t *p = buf + 1 + PROTO_HEADER_BYTES;
    put_header(buf, PROTO_TYPE_SAMPLE, seq);
    p += put_u16(p, (uint16_t)s->time_us);
    p += put_u16(p, (uint16_t)(s->time_us >> 16));
    for (uint8_t i = 0; i < 3; i++) p += put_u16(p, (uint16_t)s->accel[i]);
    p += put_u16(p, (uint16_t)s->temperature);
    for (uint8_t i = 0; i < 3; i++) p += put_u16(p, (uint16_t)s->gyro[i]);
    *p++ = s->mag_status;
    for (uint8_t i = 0; i < 3; i++) p += put_u16(p, (uint16_t)s->mag[i]);
    return finish(buf, PROTO_HEADER_BYTES + PROTO_SAMPLE_PAYLOAD);
}

uint8_t proto_build_info(uint8_t *buf, uint16_t seq, const proto_info_t *info)
{
    uint8_t *p = buf + 1 + PROTO_HEADER_BYTES;
    put_header(buf, PROTO_TYPE_INFO, seq);
    *p++ = PROTO_VERSION;
    for (uint8_t i = 0; i < 3; i++) *p++ = info->fw_version[i];
    *p++ = info->who_am_i;
    *p++ = info->ak8963_wia;
    for (uint8_t i = 0; i < 3; i++) *p++ = info->asa[i];
    *p++ = info->gyro_fs_code;
    *p++ = info->accel_fs_code;
    *p++ = info->dlpf_cfg;
    p += put_u16(p, info->rate_hz);
    *p++ = info->mag_mode;
    *p++ = info->flags;
    return finish(buf, PROTO_HEADER_BYTES + PROTO_INFO_PAYLOAD);
}

uint8_t proto_build_text(uint8_t *buf, uint16_t seq, uint8_t severity, const char *text,
                         uint8_t len, uint8_t max_chars)
{
    uint8_t *p = buf + 1 + PROTO_HEADER_BYTES;
    if (max_chars > PROTO_TEXT_MAX_CHARS) max_chars = PROTO_TEXT_MAX_CHARS;
    if (len > max_chars) {
        len = max_chars;
        /* Back up over continuation bytes (10xxxxxx) so no character is cut in half. */
        while (len > 0 && ((uint8_t)text[len] & 0xC0) == 0x80) len--;
    }
    put_header(buf, PROTO_TYPE_TEXT, seq);
    *p++ = severity;
    for (uint8_t i = 0; i < len; i++) *p++ = (uint8_t)text[i];
    return finish(buf, (uint8_t)(PROTO_HEADER_BYTES + 1 + len));
}

static uint8_t payload_length(uint8_t type)
{
    switch (type) {
    case PROTO_CMD_SET_RATE: return 2;
    case PROTO_CMD_SET_RANGES: return 3;
    case PROTO_CMD_REQUEST_INFO: return 0;
    case PROTO_CMD_SET_FORMAT: return 1;
    default: return 0xFF;
    }
}

proto_error_t proto_parse_command(uint8_t *frame, uint16_t n, proto_command_t *cmd,
                                  uint8_t *bad_type)
{
    int16_t len = proto_cobs_decode(frame, n, frame);
    if (len < 0) return PROTO_ERR_COBS;
    if (len < PROTO_HEADER_BYTES + PROTO_CRC_BYTES || len > PROTO_MAX_PACKET_BYTES)
        return PROTO_ERR_LENGTH;
    uint8_t body = (uint8_t)(len - PROTO_CRC_BYTES);
    uint16_t crc = (uint16_t)(frame[body] | ((uint16_t)frame[body + 1] << 8));
    if (proto_crc16(frame, body) != crc) return PROTO_ERR_CRC;
    uint8_t type = frame[0];
    uint8_t expected = payload_length(type);
    if (expected == 0xFF) {
        if (bad_type) *bad_type = type;
        return PROTO_ERR_TYPE;
    }
    if (body - PROTO_HEADER_BYTES != expected) return PROTO_ERR_LENGTH;
    const uint8_t *p = frame + PROTO_HEADER_BYTES;
    cmd->type = type;
    cmd->seq = (uint16_t)(frame[1] | ((uint16_t)frame[2] << 8));
    cmd->rate_hz = 0;
    cmd->gyro_fs_code = cmd->accel_fs_code = cmd->dlpf_cfg = cmd->text_format = 0;
    switch (type) {
    case PROTO_CMD_SET_RATE: cmd->rate_hz = (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); break;
    case PROTO_CMD_SET_RANGES:
        cmd->gyro_fs_code = p[0];
        cmd->accel_fs_code = p[1];
        cmd->dlpf_cfg = p[2];
        break;
    case PROTO_CMD_SET_FORMAT:
        if (p[0] > 1) return PROTO_ERR_VALUE;
        cmd->text_format = p[0];
        break;
    default: break;
    }
    return PROTO_OK;
}

void proto_rx_init(proto_rx_t *rx)
{
    rx->len = 0;
    rx->overflow = 0;
}

proto_rx_status_t proto_rx_feed(proto_rx_t *rx, uint8_t byte, proto_command_t *cmd,
                                proto_error_t *err, uint8_t *bad_type)
{
    if (byte != 0) {
        if (rx->len < PROTO_RX_BUFFER_BYTES)
            rx->buf[rx->len++] = byte;
        else
            rx->overflow = 1;
        return PROTO_RX_PENDING;
    }
    uint8_t len = rx->len;
    uint8_t overflow = rx->overflow;
    proto_rx_init(rx);
    if (overflow) return PROTO_RX_TOO_LONG;
    if (len == 0) return PROTO_RX_PENDING; /* empty frame */
    *err = proto_parse_command(rx->buf, len, cmd, bad_type);
    return *err == PROTO_OK ? PROTO_RX_COMMAND : PROTO_RX_INVALID;
}

uint8_t proto_rate_valid(uint16_t rate_hz)
{
    return rate_hz >= PROTO_RATE_MIN_HZ && rate_hz <= PROTO_RATE_MAX_HZ;
}

uint8_t proto_rate_divider(uint16_t rate_hz)
{
    if (!proto_rate_valid(rate_hz)) return 0xFF;
    /* round(1000 / r) with halves up, in integers: floor((2000 + r) / (2 r)). */
    return (uint8_t)((2000u + rate_hz) / (2u * rate_hz) - 1u);
}

uint16_t proto_rate_from_divider(uint8_t smplrt_div)
{
    return (uint16_t)(1000u / (1u + smplrt_div));
}

uint8_t proto_ranges_valid(uint8_t gyro_fs_code, uint8_t accel_fs_code, uint8_t dlpf_cfg)
{
    return gyro_fs_code <= PROTO_FS_CODE_MAX && accel_fs_code <= PROTO_FS_CODE_MAX &&
           dlpf_cfg >= PROTO_DLPF_MIN && dlpf_cfg <= PROTO_DLPF_MAX;
}

uint8_t proto_put_int(char *dst, int32_t v)
{
    char digits[10];
    uint8_t n = 0, len = 0;
    uint32_t u = (uint32_t)v;
    if (v < 0) {
        dst[len++] = '-';
        u = 0u - u;
    }
    while (u > 0xFFFFu) { /* 32-bit division only for the digits that need it (slow on AVR) */
        digits[n++] = (char)('0' + (u % 10u));
        u /= 10u;
    }
    uint16_t w = (uint16_t)u;
    do {
        digits[n++] = (char)('0' + (w % 10u));
        w /= 10u;
    } while (w);
    while (n) dst[len++] = digits[--n];
    return len;
}

uint8_t proto_put_hex8(char *dst, uint8_t v)
{
    static const char hex[] = "0123456789abcdef";
    dst[0] = hex[v >> 4];
    dst[1] = hex[v & 0x0F];
    return 2;
}

static uint8_t put_triple(char *dst, const int16_t v[3], char end)
{
    uint8_t len = proto_put_int(dst, v[0]);
    dst[len++] = ' ';
    len += proto_put_int(dst + len, v[1]);
    dst[len++] = ' ';
    len += proto_put_int(dst + len, v[2]);
    dst[len++] = end;
    return len;
}

uint8_t proto_format_text_line(char *dst, const int16_t accel[3], const int16_t gyro[3],
                               const int16_t mag[3])
{
    uint8_t len = put_triple(dst, accel, ';');
    len += put_triple(dst + len, gyro, ';');
    len += put_triple(dst + len, mag, '\n');
    return len;
}

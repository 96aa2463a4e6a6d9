/* Host-side runner for the firmware's protocol code (firmware/imu_bridge/protocol.c).
 *
 * Built with the host C compiler by tests/firmware/test_firmware_protocol.py, which compares
 * its answers with firmware/protocol-vectors.json. It reads one request per line on stdin and
 * writes one answer line per request on stdout (hex strings are lowercase, no separators):
 *
 *   crc HEX                                   -> CRC as a decimal number
 *   cobs_encode HEX                           -> encoded hex, delimiter included (n <= 254)
 *   cobs_decode HEX                           -> decoded hex, or "error"
 *   sample SEQ TIME AX AY AZ T GX GY GZ STATUS MX MY MZ       -> wire hex
 *   info SEQ MAJ MIN PATCH WHO WIA AX AY AZ GFS AFS DLPF RATE MODE FLAGS  -> wire hex
 *   text SEQ SEVERITY MAX_CHARS HEX           -> wire hex (HEX: the UTF-8 text, "-" if empty)
 *   parse HEX                                 -> the frame (no delimiter) as parsed, see below
 *   rx HEX                                    -> bytes fed one by one to the receiver; the
 *                                                events it reports, separated by " | "
 *   line AX AY AZ GX GY GZ MX MY MZ           -> the text-format line, "\n" written as "\\n"
 *   rate R                                    -> "VALID DIV PRODUCED_HZ" (DIV 255 if invalid)
 *   ranges G A D                              -> 1 if SET_RANGES accepts the codes, else 0
 *
 * A parsed command prints as "command TYPE SEQ RATE GYRO ACCEL DLPF TEXT_FORMAT" (numbers in
 * decimal, TYPE in hex), a rejected frame as "invalid ERROR TYPE" (ERROR one of cobs, length,
 * crc, type, value; TYPE the packet's type byte in hex for "type", else 00), an overlong frame
 * as "too_long".
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "protocol.h"

#define MAX_BYTES 1024

static int parse_hex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = strlen(hex);
    if (strcmp(hex, "-") == 0) return 0;
    if (n % 2 || n / 2 > cap) return -1;
    for (size_t i = 0; i < n / 2; i++) {
        unsigned v;
        if (sscanf(hex + 2 * i, "%2x", &v) != 1) return -1;
        out[i] = (uint8_t)v;
    }
    return (int)(n / 2);
}

static void print_hex(const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++) printf("%02x", p[i]);
    printf("\n");
}

static const char *error_name(proto_error_t e)
{
    switch (e) {
    case PROTO_ERR_COBS: return "cobs";
    case PROTO_ERR_LENGTH: return "length";
    case PROTO_ERR_CRC: return "crc";
    case PROTO_ERR_TYPE: return "type";
    case PROTO_ERR_VALUE: return "value";
    default: return "ok";
    }
}

static void print_command(const proto_command_t *c)
{
    printf("command %02x %u %u %u %u %u %u", c->type, c->seq, c->rate_hz, c->gyro_fs_code,
           c->accel_fs_code, c->dlpf_cfg, c->text_format);
}

/* Split line into at most max whitespace-separated words. */
static int words(char *line, char **out, int max)
{
    int n = 0;
    for (char *w = strtok(line, " \t\r\n"); w && n < max; w = strtok(NULL, " \t\r\n")) out[n++] = w;
    return n;
}

static long num(const char *s) { return strtol(s, NULL, 0); }

static int run(char **w, int n)
{
    static uint8_t buf[MAX_BYTES + 2];
    static uint8_t data[MAX_BYTES];
    const char *op = w[0];
    if (strcmp(op, "crc") == 0 && n == 2) {
        int len = parse_hex(w[1], data, MAX_BYTES);
        if (len < 0) return -1;
        printf("%u\n", proto_crc16(data, (uint16_t)len));
    } else if (strcmp(op, "cobs_encode") == 0 && n == 2) {
        int len = parse_hex(w[1], buf + 1, 254);
        if (len < 0) return -1;
        print_hex(buf, proto_cobs_encode_in_place(buf, (uint8_t)len));
    } else if (strcmp(op, "cobs_decode") == 0 && n == 2) {
        int len = parse_hex(w[1], data, MAX_BYTES);
        if (len < 0) return -1;
        int16_t out = proto_cobs_decode(data, (uint16_t)len, data); /* in place, as the firmware */
        if (out < 0)
            printf("error\n");
        else
            print_hex(data, (size_t)out);
    } else if (strcmp(op, "sample") == 0 && n == 14) {
        proto_sample_t s;
        s.time_us = (uint32_t)strtoul(w[2], NULL, 0);
        for (int i = 0; i < 3; i++) {
            s.accel[i] = (int16_t)num(w[3 + i]);
            s.gyro[i] = (int16_t)num(w[7 + i]);
            s.mag[i] = (int16_t)num(w[11 + i]);
        }
        s.temperature = (int16_t)num(w[6]);
        s.mag_status = (uint8_t)num(w[10]);
        print_hex(buf, proto_build_sample(buf, (uint16_t)num(w[1]), &s));
    } else if (strcmp(op, "info") == 0 && n == 16) {
        proto_info_t info;
        for (int i = 0; i < 3; i++) {
            info.fw_version[i] = (uint8_t)num(w[2 + i]);
            info.asa[i] = (uint8_t)num(w[7 + i]);
        }
        info.who_am_i = (uint8_t)num(w[5]);
        info.ak8963_wia = (uint8_t)num(w[6]);
        info.gyro_fs_code = (uint8_t)num(w[10]);
        info.accel_fs_code = (uint8_t)num(w[11]);
        info.dlpf_cfg = (uint8_t)num(w[12]);
        info.rate_hz = (uint16_t)num(w[13]);
        info.mag_mode = (uint8_t)num(w[14]);
        info.flags = (uint8_t)num(w[15]);
        print_hex(buf, proto_build_info(buf, (uint16_t)num(w[1]), &info));
    } else if (strcmp(op, "text") == 0 && n == 5) {
        int len = parse_hex(w[4], data, 255);
        if (len < 0) return -1;
        print_hex(buf, proto_build_text(buf, (uint16_t)num(w[1]), (uint8_t)num(w[2]),
                                        (const char *)data, (uint8_t)len, (uint8_t)num(w[3])));
    } else if (strcmp(op, "parse") == 0 && n == 2) {
        int len = parse_hex(w[1], data, MAX_BYTES);
        if (len < 0) return -1;
        proto_command_t cmd;
        uint8_t bad_type = 0;
        proto_error_t e = proto_parse_command(data, (uint16_t)len, &cmd, &bad_type);
        if (e == PROTO_OK)
            print_command(&cmd);
        else
            printf("invalid %s %02x", error_name(e), e == PROTO_ERR_TYPE ? bad_type : 0);
        printf("\n");
    } else if (strcmp(op, "rx") == 0 && n == 2) {
        int len = parse_hex(w[1], data, MAX_BYTES);
        if (len < 0) return -1;
        proto_rx_t rx;
        proto_rx_init(&rx);
        int events = 0;
        for (int i = 0; i < len; i++) {
            proto_command_t cmd;
            proto_error_t e = PROTO_OK;
            uint8_t bad_type = 0;
            proto_rx_status_t st = proto_rx_feed(&rx, data[i], &cmd, &e, &bad_type);
            if (st == PROTO_RX_PENDING) continue;
            if (events++) printf(" | ");
            if (st == PROTO_RX_COMMAND)
                print_command(&cmd);
            else if (st == PROTO_RX_TOO_LONG)
                printf("too_long");
            else
                printf("invalid %s %02x", error_name(e), e == PROTO_ERR_TYPE ? bad_type : 0);
        }
        printf("\n");
    } else if (strcmp(op, "line") == 0 && n == 10) {
        int16_t a[3], g[3], m[3];
        char line[PROTO_TEXT_LINE_MAX + 1];
        for (int i = 0; i < 3; i++) {
            a[i] = (int16_t)num(w[1 + i]);
            g[i] = (int16_t)num(w[4 + i]);
            m[i] = (int16_t)num(w[7 + i]);
        }
        uint8_t len = proto_format_text_line(line, a, g, m);
        if (len > PROTO_TEXT_LINE_MAX || line[len - 1] != '\n') return -1;
        line[len - 1] = 0;
        printf("%s\\n\n", line);
    } else if (strcmp(op, "rate") == 0 && n == 2) {
        uint16_t r = (uint16_t)num(w[1]);
        uint8_t div = proto_rate_divider(r);
        unsigned produced = div == 0xFF ? 0u : proto_rate_from_divider(div);
        printf("%u %u %u\n", proto_rate_valid(r), div, produced);
    } else if (strcmp(op, "ranges") == 0 && n == 4) {
        uint8_t g = (uint8_t)num(w[1]), a = (uint8_t)num(w[2]), d = (uint8_t)num(w[3]);
        printf("%u\n", proto_ranges_valid(g, a, d));
    } else {
        return -1;
    }
    return 0;
}

int main(void)
{
    static char line[8192];
    char *w[20];
    while (fgets(line, sizeof line, stdin)) {
        int n = words(line, w, 20);
        if (n == 0) continue;
        if (run(w, n) != 0) {
            printf("bad request\n");
            fprintf(stderr, "bad request: %s\n", w[0]);
            return 2;
        }
    }
    return 0;
}

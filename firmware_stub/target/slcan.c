/* slcan.c: see slcan.h. */
#include "slcan.h"

#include <string.h>

static const char k_hex[] = "0123456789ABCDEF";

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

/* n hex digits at p into *out; false on a bad digit */
static bool parse_hex(const char *p, size_t n, uint32_t *out)
{
    uint32_t v = 0u;
    for (size_t i = 0; i < n; i++) {
        const int d = hex_value(p[i]);
        if (d < 0) {
            return false;
        }
        v = (v << 4) | (uint32_t)d;
    }
    *out = v;
    return true;
}

static void set(char reply[SLCAN_REPLY_MAX], const char *text)
{
    const size_t n = strlen(text);
    memcpy(reply, text, n + 1u);
}

static slcan_event_t error(char reply[SLCAN_REPLY_MAX])
{
    set(reply, "\a");
    return SLCAN_ERROR;
}

static slcan_event_t ok(char reply[SLCAN_REPLY_MAX])
{
    set(reply, "\r");
    return SLCAN_REPLY;
}

/* a query of one letter: its fixed answer */
static slcan_event_t answer(size_t n, const char *text, char reply[SLCAN_REPLY_MAX])
{
    if (n != 1u) {
        return error(reply);
    }
    set(reply, text);
    return SLCAN_REPLY;
}

static slcan_event_t frame_line(slcan_t *s, const char *l, size_t n, slcan_frame_t *f, char reply[SLCAN_REPLY_MAX])
{
    const bool ext = (l[0] == 'T' || l[0] == 'R');
    const bool remote = (l[0] == 'r' || l[0] == 'R');
    const size_t id_len = ext ? 8u : 3u;
    uint32_t id, dlc;
    if (n < 1u + id_len + 1u || !parse_hex(&l[1], id_len, &id) || !parse_hex(&l[1u + id_len], 1u, &dlc) || dlc > 8u) {
        return error(reply);
    }
    const size_t data_len = remote ? 0u : 2u * dlc;
    if (n != 1u + id_len + 1u + data_len || id > (ext ? 0x1FFFFFFFu : 0x7FFu)) {
        return error(reply);
    }
    memset(f, 0, sizeof *f);
    f->id = id;
    f->extended = ext;
    f->remote = remote;
    f->len = (uint8_t)dlc;
    for (size_t i = 0; i < data_len / 2u; i++) {
        uint32_t b;
        if (!parse_hex(&l[1u + id_len + 1u + 2u * i], 2u, &b)) {
            return error(reply);
        }
        f->data[i] = (uint8_t)b;
    }
    if (!s->open || s->listen_only) {
        return error(reply); /* Lawicel: no frames while closed (or only listening) */
    }
    set(reply, ext ? "Z\r" : "z\r");
    return SLCAN_FRAME;
}

static slcan_event_t line(slcan_t *s, const char *l, size_t n, slcan_frame_t *f, char reply[SLCAN_REPLY_MAX])
{
    uint32_t v;
    switch (l[0]) {
    case 't':
    case 'T':
    case 'r':
    case 'R': return frame_line(s, l, n, f, reply);
    case 'O':
    case 'L':
        if (n != 1u) {
            return error(reply);
        }
        s->open = true;
        s->listen_only = (l[0] == 'L');
        return ok(reply);
    case 'C':
        if (n != 1u) {
            return error(reply);
        }
        s->open = false;
        s->listen_only = false;
        return ok(reply);
    case 'S': /* S0..S8: 10 k .. 1 Mbit/s (no bus here: accepted) */
        return (n == 2u && l[1] >= '0' && l[1] <= '8') ? ok(reply) : error(reply);
    case 's': /* BTR0 BTR1 */ return (n == 5u && parse_hex(&l[1], 4u, &v)) ? ok(reply) : error(reply);
    case 'Z': /* timestamps off / on */
        if (n != 2u || (l[1] != '0' && l[1] != '1')) {
            return error(reply);
        }
        s->timestamps = (l[1] == '1');
        return ok(reply);
    case 'M': /* acceptance code and mask: all pass */
    case 'm': return (n == 9u && parse_hex(&l[1], 8u, &v)) ? ok(reply) : error(reply);
    case 'W':
    case 'X': return (n == 2u) ? ok(reply) : error(reply);
    case 'V': return answer(n, "V1013\r", reply); /* hardware 1.0, software 1.3 */
    case 'v': return answer(n, "vHC01\r", reply);
    case 'N': return answer(n, "NHC01\r", reply); /* serial number */
    case 'F': return answer(n, "F00\r", reply);   /* status flags: none */
    default: return error(reply);
    }
}

void slcan_init(slcan_t *s)
{
    memset(s, 0, sizeof *s);
}

slcan_event_t slcan_feed(slcan_t *s, uint8_t byte, slcan_frame_t *frame, char reply[SLCAN_REPLY_MAX])
{
    reply[0] = '\0';
    if (byte == '\r') {
        const size_t n = s->len;
        const bool overlong = s->overlong;
        s->len = 0u;
        s->overlong = false;
        if (overlong) {
            return error(reply);
        }
        if (n == 0u) {
            return SLCAN_NONE; /* an empty line (python-can's empty data-bitrate code): nothing to answer */
        }
        return line(s, s->line, n, frame, reply);
    }
    if (byte == '\n' && s->len == 0u) {
        return SLCAN_NONE; /* CR LF from a terminal */
    }
    if (s->len >= SLCAN_LINE_MAX) {
        s->overlong = true;
        return SLCAN_NONE;
    }
    s->line[s->len++] = (char)byte;
    return SLCAN_NONE;
}

size_t slcan_format(const slcan_frame_t *f, char out[SLCAN_REPLY_MAX])
{
    size_t n = 0u;
    const uint8_t len = (f->len > 8u) ? 8u : f->len;
    out[n++] = f->remote ? (f->extended ? 'R' : 'r') : (f->extended ? 'T' : 't');
    const unsigned digits = f->extended ? 8u : 3u;
    for (unsigned i = 0; i < digits; i++) {
        out[n++] = k_hex[(f->id >> (4u * (digits - 1u - i))) & 0xFu];
    }
    out[n++] = k_hex[len];
    for (uint8_t i = 0; !f->remote && i < len; i++) {
        out[n++] = k_hex[f->data[i] >> 4];
        out[n++] = k_hex[f->data[i] & 0xFu];
    }
    out[n++] = '\r';
    out[n] = '\0';
    return n;
}

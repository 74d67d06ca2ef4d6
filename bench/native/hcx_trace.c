/*
 * hcx_trace.c: the trace's lines of a block of records (hcx.h), as python-can's candump log and ASC
 * writers print them (bench/output/trace.py holds the two to the same bytes). Apart from the exchange:
 * it formats, never touches a socket.
 */
#include "hcx.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static const char k_hex[] = "0123456789ABCDEF";

/* v in decimal, at least `digits` digits (zero-padded) */
static char *put_dec(char *o, unsigned long long v, unsigned digits)
{
    char tmp[24];
    unsigned len = 0u;
    do {
        tmp[len++] = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    while (len < digits) {
        tmp[len++] = '0';
    }
    while (len > 0u) {
        *o++ = tmp[--len];
    }
    return o;
}

/* v in upper-case hex, at least `digits` digits (zero-padded) */
static char *put_hex(char *o, unsigned v, unsigned digits)
{
    char tmp[8];
    unsigned len = 0u;
    do {
        tmp[len++] = k_hex[v & 0xFu];
        v >>= 4;
    } while (v != 0u);
    while (len < digits) {
        tmp[len++] = '0';
    }
    while (len > 0u) {
        *o++ = tmp[--len];
    }
    return o;
}

/* a time in us as "%lld.%06lld" prints it (the printf itself for a negative time, which none is) */
static char *put_us(char *o, long long us)
{
    if (us < 0) {
        return o + sprintf(o, "%lld.%06lld", us / 1000000, us % 1000000);
    }
    o = put_dec(o, (unsigned long long)us / 1000000u, 1u);
    *o++ = '.';
    return put_dec(o, (unsigned long long)us % 1000000u, 6u);
}

size_t hcx_format_log(const hcx_frame_t *f, size_t n, const char *channel, char *out, size_t cap)
{
    if (cap < n * (HCX_LINE_MAX + strlen(channel))) {
        return 0u;
    }
    const size_t chan_len = strlen(channel);
    char *o = out;
    for (size_t i = 0; i < n; i++) {
        *o++ = '(';
        o = put_us(o, llrint(f[i].t_s * 1e6));
        *o++ = ')';
        *o++ = ' ';
        memcpy(o, channel, chan_len);
        o += chan_len;
        *o++ = ' ';
        o = put_hex(o, (unsigned)f[i].can_id, 3u);
        *o++ = '#';
        for (size_t b = 0; b < 8u; b++) {
            *o++ = k_hex[f[i].data[b] >> 4];
            *o++ = k_hex[f[i].data[b] & 0xFu];
        }
        memcpy(o, f[i].rx ? " R\n" : " T\n", 3u);
        o += 3;
    }
    return (size_t)(o - out);
}

size_t hcx_format_asc(const hcx_frame_t *f, size_t n, double started_s, unsigned channel, char *out, size_t cap)
{
    if (cap < n * HCX_LINE_MAX) {
        return 0u;
    }
    char *o = out;
    for (size_t i = 0; i < n; i++) {
        *o++ = ' ';
        o = put_us(o, llrint((f[i].t_s - started_s) * 1e6));
        *o++ = ' ';
        o = put_dec(o, channel, 1u);
        *o++ = ' ';
        *o++ = ' ';
        char *id = o;
        o = put_hex(o, (unsigned)f[i].can_id, 1u);
        while (o - id < 15) { /* %-15X */
            *o++ = ' ';
        }
        *o++ = ' ';
        memcpy(o, f[i].rx ? "Rx   d 8" : "Tx   d 8", 8u);
        o += 8;
        for (size_t b = 0; b < 8u; b++) {
            *o++ = ' ';
            *o++ = k_hex[f[i].data[b] >> 4];
            *o++ = k_hex[f[i].data[b] & 0xFu];
        }
        *o++ = '\n';
    }
    return (size_t)(o - out);
}

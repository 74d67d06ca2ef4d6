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

static char *put_us(char *o, long long us)
{
    return o + sprintf(o, "%lld.%06lld", us / 1000000, us % 1000000);
}

size_t hcx_format_log(const hcx_frame_t *f, size_t n, const char *channel, char *out, size_t cap)
{
    if (cap < n * (HCX_LINE_MAX + strlen(channel))) {
        return 0u;
    }
    char *o = out;
    for (size_t i = 0; i < n; i++) {
        *o++ = '(';
        o = put_us(o, llrint(f[i].t_s * 1e6));
        o += sprintf(o, ") %s %03X#", channel, (unsigned)f[i].can_id);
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
        o += sprintf(o, " %u  %-15X %s d 8", channel, (unsigned)f[i].can_id, f[i].rx ? "Rx  " : "Tx  ");
        for (size_t b = 0; b < 8u; b++) {
            *o++ = ' ';
            *o++ = k_hex[f[i].data[b] >> 4];
            *o++ = k_hex[f[i].data[b] & 0xFu];
        }
        *o++ = '\n';
    }
    return (size_t)(o - out);
}

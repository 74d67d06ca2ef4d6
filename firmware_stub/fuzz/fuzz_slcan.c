/*
 * fuzz_slcan.c: libFuzzer target for the firmware's SLCAN line protocol (firmware_stub/target/slcan.c).
 *
 * The input is the byte stream of a serial link, fed to an open adapter a byte at a time. Checked on
 * every byte: the reply is terminated within SLCAN_REPLY_MAX and is BEL exactly when the event is an
 * error; the line never outgrows its buffer; a frame has a DLC of at most 8 and an id in its range, and
 * its own line (slcan_format) read back by a second adapter gives the same frame. Any crash, hang or
 * sanitizer report is a finding too.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "slcan.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void require(int cond)
{
    if (!cond) {
        abort();
    }
}

static void same_frame_back(const slcan_frame_t *f)
{
    char line[SLCAN_REPLY_MAX];
    const size_t n = slcan_format(f, line);
    require(n < SLCAN_REPLY_MAX && line[n] == '\0' && line[n - 1u] == '\r');
    slcan_t back;
    slcan_init(&back);
    back.open = true;
    slcan_frame_t g;
    char reply[SLCAN_REPLY_MAX];
    slcan_event_t ev = SLCAN_NONE;
    for (size_t i = 0; i < n; i++) {
        ev = slcan_feed(&back, (uint8_t)line[i], &g, reply);
    }
    require(ev == SLCAN_FRAME);
    require(g.id == f->id && g.extended == f->extended && g.remote == f->remote && g.len == f->len);
    require(f->remote || memcmp(g.data, f->data, f->len) == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    slcan_t s;
    slcan_init(&s);
    s.open = (size > 0u && (data[0] & 1u) != 0u); /* half the inputs start on an open adapter */
    for (size_t i = 0; i < size; i++) {
        slcan_frame_t f;
        char reply[SLCAN_REPLY_MAX];
        memset(reply, 'x', sizeof reply);
        const slcan_event_t ev = slcan_feed(&s, data[i], &f, reply);
        require(memchr(reply, '\0', sizeof reply) != NULL);
        require(s.len <= SLCAN_LINE_MAX);
        require((ev == SLCAN_ERROR) == (strcmp(reply, "\a") == 0));
        require(ev != SLCAN_NONE || reply[0] == '\0');
        if (ev == SLCAN_FRAME) {
            require(f.len <= 8u && f.id <= (f.extended ? 0x1FFFFFFFu : 0x7FFu));
            require(strcmp(reply, f.extended ? "Z\r" : "z\r") == 0);
            same_frame_back(&f);
        }
    }
    return 0;
}

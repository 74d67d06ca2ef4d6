/*
 * main.c: the heading computer as bare-metal firmware, the pure core behind an SLCAN serial link.
 *
 * The shell of a real unit's CAN controller is here a serial port speaking SLCAN, as a USB-serial CAN
 * adapter does: each frame line from the bench goes to hc_handle_frame, each reply frame goes back as a
 * line, hc_poll runs every millisecond (heartbeat, health). The UART is received by interrupt into a
 * ring; with nothing to do the processor sleeps (WFI) until the UART or SysTick wakes it. A malformed
 * line, and each byte the ring had no room for, is counted in LINK_ERRORS; a remote frame is counted as
 * on a CAN bus (REJECTED_REMOTE). No heap, no libc beyond memcpy/memset and libm.
 */
#include "board.h"
#include "hc_core.h"
#include "slcan.h"

static void send_frames(const slcan_t *sl, const hc_frame_t *tx, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        if (!sl->open) {
            continue; /* a closed adapter puts nothing on the link */
        }
        slcan_frame_t f = {.id = tx[i].id & 0x1FFFFFFFu,
                           .extended = (tx[i].id > 0x7FFu),
                           .remote = false,
                           .len = tx[i].len,
                           .data = {0}};
        for (uint8_t b = 0; b < 8u; b++) {
            f.data[b] = tx[i].data[b];
        }
        char line[SLCAN_REPLY_MAX];
        board_uart_write(line, (uint32_t)slcan_format(&f, line));
    }
}

int main(void)
{
    board_init();
    static hc_state_storage_t storage; /* the core's state, opaque here */
    hc_state_t *const hc = (hc_state_t *)(void *)&storage;
    hc_init(hc, board_now_us());
    static slcan_t sl;
    slcan_init(&sl);
    hc_frame_t tx[HC_TX_MAX];
    hc_us_t last_poll_us = board_now_us();
    uint32_t lost_told = 0u;
    for (;;) {
        const int c = board_uart_getc();
        for (const uint32_t lost = board_uart_lost(); lost_told != lost; lost_told++) {
            hc_note_link_error(hc);
        }
        if (c >= 0) {
            slcan_frame_t f;
            char reply[SLCAN_REPLY_MAX];
            const slcan_event_t ev = slcan_feed(&sl, (uint8_t)c, &f, reply);
            if (ev != SLCAN_NONE) {
                uint32_t len = 0u;
                while (reply[len] != '\0') {
                    len++;
                }
                board_uart_write(reply, len);
            }
            if (ev == SLCAN_ERROR) {
                hc_note_link_error(hc);
            } else if (ev == SLCAN_FRAME && f.remote) {
                hc_note_remote_frame(hc);
            } else if (ev == SLCAN_FRAME) {
                const uint32_t key = f.extended ? (f.id | HC_ID_EXTENDED) : f.id;
                send_frames(&sl, tx, hc_handle_frame(hc, board_now_us(), key, f.data, f.len, tx, HC_TX_MAX));
            }
        }
        const hc_us_t now_us = board_now_us();
        if (now_us - last_poll_us >= 1000) {
            last_poll_us = now_us;
            send_frames(&sl, tx, hc_poll(hc, now_us, tx, HC_TX_MAX));
        }
        if (c < 0) {
            board_idle();
        }
    }
}

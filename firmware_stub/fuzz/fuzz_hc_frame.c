/*
 * fuzz_hc_frame.c: libFuzzer target for the core's frame entry point and the generated decoders.
 *
 * One input is a sequence of frames for a fresh unit: each record is
 *   selector (below 0xC0: frame sel % 12 of the DBC, with a valid CRC when sel is odd; else a raw
 *   11-bit id), length (0..64), time step (ms; 255: a jump of 2^40 us, to reach the far times),
 *   then that many payload bytes (taken from what is left).
 * Every frame goes through hc_handle_frame and every generated unpack function, and hc_poll runs
 * between frames. Any crash, hang, leak or sanitizer report is a finding.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "hc_can.h"
#include "hc_core.h"
#include "hc_wrap.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* Every frame of the DBC, in the order of its ids (bench/apps/vectors.py's fuzz_corpus uses the same). */
static const uint32_t k_ids[] = {
    HC_CAN_HC_COMMAND_FRAME_ID,   HC_CAN_ALIGN_ENTRY_FRAME_ID,  HC_CAN_HC_CONFIG_FRAME_ID,
    HC_CAN_INTEG_COUNTS_FRAME_ID, HC_CAN_ATTITUDE_FRAME_ID,     HC_CAN_ATTITUDE_TILT_FRAME_ID,
    HC_CAN_HC_HEALTH_FRAME_ID,    HC_CAN_HC_BIAS_FRAME_ID,      HC_CAN_HC_BIAS_RATE_FRAME_ID,
    HC_CAN_HC_COUNTERS_FRAME_ID,  HC_CAN_HC_HEARTBEAT_FRAME_ID, HC_CAN_HC_CONFIG_REPORT_FRAME_ID};
_Static_assert(sizeof k_ids / sizeof k_ids[0] == 12u, "one id per frame of the DBC");

static void decode_all(const uint8_t *p, size_t n)
{
    struct hc_can_hc_command_t a;
    struct hc_can_align_entry_t b;
    struct hc_can_hc_config_t c;
    struct hc_can_integ_counts_t d;
    struct hc_can_attitude_t e;
    struct hc_can_attitude_tilt_t f;
    struct hc_can_hc_health_t g;
    struct hc_can_hc_bias_t h;
    struct hc_can_hc_bias_rate_t i;
    struct hc_can_hc_counters_t j;
    struct hc_can_hc_heartbeat_t k;
    struct hc_can_hc_config_report_t l;
    (void)hc_can_hc_command_unpack(&a, p, n);
    (void)hc_can_align_entry_unpack(&b, p, n);
    (void)hc_can_hc_config_unpack(&c, p, n);
    (void)hc_can_integ_counts_unpack(&d, p, n);
    (void)hc_can_attitude_unpack(&e, p, n);
    (void)hc_can_attitude_tilt_unpack(&f, p, n);
    (void)hc_can_hc_health_unpack(&g, p, n);
    (void)hc_can_hc_bias_unpack(&h, p, n);
    (void)hc_can_hc_bias_rate_unpack(&i, p, n);
    (void)hc_can_hc_counters_unpack(&j, p, n);
    (void)hc_can_hc_heartbeat_unpack(&k, p, n);
    (void)hc_can_hc_config_report_unpack(&l, p, n);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static hc_state_storage_t storage;
    hc_state_t *s = (hc_state_t *)(void *)&storage;
    hc_frame_t tx[HC_TX_MAX];
    hc_us_t now_us = 0;
    hc_init(s, now_us);
    size_t pos = 0;
    while (pos + 3u <= size) {
        const uint8_t sel = data[pos], len_byte = data[pos + 1], dt_ms = data[pos + 2];
        pos += 3u;
        const uint32_t id = (sel < 0xC0u) ? k_ids[sel % (sizeof k_ids / sizeof k_ids[0])]
                                          : ((uint32_t)(sel & 0x3Fu) << 5) | (uint32_t)(len_byte >> 3);
        size_t len = (size_t)(len_byte % 65u);
        if (len > size - pos) {
            len = size - pos;
        }
        uint8_t frame[64];
        memcpy(frame, &data[pos], len);
        if (len == 8u && (sel & 1u)) { /* half the 8-byte frames get a valid CRC, to reach the handlers */
            frame[7] = hc_frame_crc(frame);
        }
        pos += len;
        now_us += (dt_ms == 255u) ? ((hc_us_t)1 << 40) : (hc_us_t)dt_ms * 1000;
        (void)hc_handle_frame(s, now_us, id, frame, len, tx, (size_t)(dt_ms % (HC_TX_MAX + 1u)));
        (void)hc_poll(s, now_us, tx, HC_TX_MAX);
        decode_all(frame, len);
        hc_attitude_t att;
        hc_attitude(s, &att);
    }
    return 0;
}

/*
 * perf.c: the cost of one update on the target, for `bench perf pil` (bench/apps/perf_pil.py), which runs
 * this image's functions in an instruction-counting emulator: perf_setup(algorithm, arithmetic) brings the
 * core to NAVIGATE (10 ms samples, 0.06 deg counts, truncation, as the report's unit), perf_frame(k) and
 * perf_update(k) then take sample k of a coning-like motion: the whole INTEG_COUNTS frame (decode, CRC,
 * update, the two reply frames) or the update alone (hc_ingest_counts). Not a firmware: main is empty.
 */
#include <stddef.h>
#include <stdint.h>

#include "hc_can.h"
#include "hc_core.h"
#include "hc_wrap.h"

#define PERF_PATTERN 64u

static hc_state_storage_t g_storage;
static hc_frame_t g_tx[HC_TX_MAX];
static uint16_t g_count[3];
/* count steps per sample, about two axes' 1.5 s and 1.6 s oscillations and a slow yaw (Section 4) */
static const int8_t k_step[PERF_PATTERN][3] = {
    {3, 0, 1},   {3, 1, 1},   {2, 1, 1},   {2, 2, 1},   {1, 2, 1},   {0, 3, 1},   {-1, 3, 1},  {-2, 2, 1},
    {-2, 2, 1},  {-3, 1, 1},  {-3, 1, 1},  {-3, 0, 1},  {-3, -1, 1}, {-2, -1, 1}, {-2, -2, 1}, {-1, -2, 1},
    {0, -3, 1},  {1, -3, 1},  {2, -2, 1},  {2, -2, 1},  {3, -1, 1},  {3, -1, 1},  {3, 0, 1},   {3, 1, 1},
    {2, 1, 1},   {2, 2, 1},   {1, 2, 1},   {0, 3, 1},   {-1, 3, 1},  {-2, 2, 1},  {-2, 2, 1},  {-3, 1, 1},
    {-3, 1, 1},  {-3, 0, 1},  {-3, -1, 1}, {-2, -1, 1}, {-2, -2, 1}, {-1, -2, 1}, {0, -3, 1},  {1, -3, 1},
    {2, -2, 1},  {2, -2, 1},  {3, -1, 1},  {3, -1, 1},  {3, 0, 1},   {3, 1, 1},   {2, 1, 1},   {2, 2, 1},
    {1, 2, 1},   {0, 3, 1},   {-1, 3, 1},  {-2, 2, 1},  {-2, 2, 1},  {-3, 1, 1},  {-3, 1, 1},  {-3, 0, 1},
    {-3, -1, 1}, {-2, -1, 1}, {-2, -2, 1}, {-1, -2, 1}, {0, -3, 1},  {1, -3, 1},  {2, -2, 1},  {2, -2, 1},
};

int32_t perf_setup(uint32_t algorithm, uint32_t arithmetic);
int32_t perf_update(uint32_t k);
uint32_t perf_frame(uint32_t k);
int main(void);

static hc_state_t *state(void)
{
    return (hc_state_t *)(void *)&g_storage;
}

static void step(uint32_t k)
{
    for (unsigned i = 0; i < 3u; i++) {
        g_count[i] = (uint16_t)(g_count[i] + (uint16_t)(int16_t)k_step[k % PERF_PATTERN][i]);
    }
}

int32_t perf_setup(uint32_t algorithm, uint32_t arithmetic)
{
    hc_state_t *s = state();
    hc_init(s, 0);
    const hc_config_t cfg = {
        10000u, 0.06 * 3.14159265358979323846 / 180.0, (uint8_t)algorithm, (uint8_t)arithmetic, 0u, 0u, 1u, 0u};
    if (!hc_configure(s, &cfg)) {
        return -1;
    }
    const double lat_rad = 45.0 * 3.14159265358979323846 / 180.0;
    if (!hc_set_entry(s, HC_CAN_ALIGN_ENTRY_ENTRY_ITEM_LATITUDE_CHOICE, lat_rad) ||
        !hc_set_entry(s, HC_CAN_ALIGN_ENTRY_ENTRY_ITEM_PITCH_CHOICE, 0.0) ||
        !hc_set_entry(s, HC_CAN_ALIGN_ENTRY_ENTRY_ITEM_ROLL_CHOICE, 0.0) ||
        !hc_set_entry(s, HC_CAN_ALIGN_ENTRY_ENTRY_ITEM_HEADING_CHOICE, 0.0) ||
        !hc_command(s, HC_MODE_ALIGN, HC_BIAS_EST_NONE)) {
        return -2;
    }
    for (uint8_t k = 0; k < 4u; k++) {
        (void)hc_ingest_counts(s, g_count, k);
    }
    return hc_command(s, HC_MODE_NAVIGATE, HC_BIAS_EST_NONE) ? 0 : -3;
}

int32_t perf_update(uint32_t k)
{
    step(k);
    return hc_ingest_counts(state(), g_count, (uint8_t)(k + 4u)) ? 1 : 0;
}

uint32_t perf_frame(uint32_t k)
{
    step(k);
    struct hc_can_integ_counts_t m = {
        .count_x = g_count[0], .count_y = g_count[1], .count_z = g_count[2], .sequence = (uint8_t)(k + 4u), .crc = 0u};
    uint8_t data[8];
    (void)hc_can_integ_counts_pack(data, &m, sizeof data);
    data[7] = hc_frame_crc(data);
    return (uint32_t)hc_handle_frame(state(), (hc_us_t)(k + 4u) * 10000, HC_CAN_INTEG_COUNTS_FRAME_ID, data, 8u, g_tx,
                                     HC_TX_MAX);
}

int main(void)
{
    return 0;
}

/*
 * hc_wrap.h: integer helpers of the heading computer, all static inline.
 *
 * Counter deltas across the 16-bit wrap, sequence distances across the 8-bit
 * wrap, binary angles (BAM: a full turn is 2^32), and the CRC-8 that guards
 * every frame of dbc/heading.dbc.
 */
#ifndef HC_WRAP_H
#define HC_WRAP_H

#include <stddef.h>
#include <stdint.h>

/* Signed change of a free-running 16-bit counter (SPEC 1: it wraps). */
static inline int32_t hc_count_delta(uint16_t now, uint16_t prev)
{
    const int32_t d = (int32_t)(uint16_t)(now - prev);
    return (d >= 32768) ? d - 65536 : d;
}

/* Forward distance from sequence number prev to now, 0..255. */
static inline uint8_t hc_seq_distance(uint8_t now, uint8_t prev)
{
    return (uint8_t)(now - prev);
}

/* Signed difference of two binary angles, in BAM. */
static inline int32_t hc_bam_diff(uint32_t a, uint32_t b)
{
    const uint32_t d = a - b;
    return (d >= 0x80000000u) ? -(int32_t)(0xFFFFFFFFu - d) - 1 : (int32_t)d;
}

/* CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF; check("123456789") = 0x4B. */
static inline uint8_t hc_crc8(const uint8_t *data, size_t len)
{
    uint8_t crc = 0xFFu;
    for (size_t i = 0; i < len; i++) {
        crc ^= data[i];
        for (int bit = 0; bit < 8; bit++) {
            crc = (uint8_t)((crc & 0x80u) ? (uint8_t)(crc << 1) ^ 0x1Du : (uint8_t)(crc << 1));
        }
    }
    return (uint8_t)(crc ^ 0xFFu);
}

/* The CRC of a frame of dbc/heading.dbc: bytes 0..6, stored in byte 7. */
static inline uint8_t hc_frame_crc(const uint8_t data[8])
{
    return hc_crc8(data, 7u);
}

#endif /* HC_WRAP_H */

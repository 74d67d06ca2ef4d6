/*
 * hcx_bits.c: the bits a block of records (hcx.h) takes on the wire, as a bus analyser counts them
 * (ISO 11898-1 classic frames): SOF through the CRC-15 with bit stuffing, then the CRC delimiter, ACK
 * slot and delimiter, 7 EOF bits and the 3-bit intermission, never stuffed. Apart from the exchange:
 * it counts, never touches a socket.
 *
 * A frame's bits are packed most significant first; the CRC and the stuffing automaton then go a byte
 * at a time by tables (built once), the last bits of a frame one at a time. The automaton's state is
 * the value and length (1 - 4) of the current run, s = 4 v + length - 1; a run reaching 5 is stuffed at
 * once (the stuff bit, of the other value, starts a run of one). Before SOF the state is "a run of one
 * recessive bit", so SOF starts a run of its own.
 */
#include "hcx.h"

#include <pthread.h>

#define BITS_EFF_FLAG 0x80000000u
#define BITS_RTR_FLAG 0x40000000u
#define BITS_ERR_FLAG 0x20000000u
#define BITS_CRC15    0x4599u
#define BITS_TAIL     13u
#define BITS_BYTES    20u /* SOF .. CRC of the longest classic frame: 1 + 32 + 6 + 4 + 64 + 15 = 122 bits */

static uint16_t g_crc[256];       /* CRC-15 of a byte fed to a CRC whose top 8 bits were the byte */
static uint8_t g_next[8][256];    /* stuffing: state after a byte */
static uint8_t g_stuffed[8][256]; /* stuffing: stuff bits inserted in a byte */
static pthread_once_t g_once = PTHREAD_ONCE_INIT;

static uint32_t crc_bit(uint32_t crc, uint32_t bit)
{
    const uint32_t nxt = bit ^ ((crc >> 14) & 1u);
    return ((crc << 1) & 0x7FFFu) ^ (nxt != 0u ? BITS_CRC15 : 0u);
}

/* one bit through the stuffing automaton; returns 1 if a stuff bit follows it */
static unsigned stuff_bit(unsigned *s, unsigned bit)
{
    const unsigned v = *s >> 2;
    const unsigned length = bit == v ? (*s & 3u) + 2u : 1u;
    if (length == 5u) {
        *s = 4u * (1u - bit);
        return 1u;
    }
    *s = 4u * bit + length - 1u;
    return 0u;
}

static void build_tables(void)
{
    for (uint32_t i = 0u; i < 256u; ++i) {
        uint32_t c = 0u;
        for (unsigned j = 8u; j > 0u; --j) {
            c = crc_bit(c, (i >> (j - 1u)) & 1u);
        }
        g_crc[i] = (uint16_t)c;
    }
    for (unsigned s0 = 0u; s0 < 8u; ++s0) {
        for (unsigned byte = 0u; byte < 256u; ++byte) {
            unsigned s = s0;
            unsigned k = 0u;
            for (unsigned j = 8u; j > 0u; --j) {
                k += stuff_bit(&s, (byte >> (j - 1u)) & 1u);
            }
            g_next[s0][byte] = (uint8_t)s;
            g_stuffed[s0][byte] = (uint8_t)k;
        }
    }
}

typedef struct {
    uint8_t b[BITS_BYTES];
    unsigned n;   /* bits written (whole bytes in b, the rest in acc) */
    uint64_t acc; /* the bits not yet a whole byte, the last written lowest */
} bitbuf_t;

static void put_bits(bitbuf_t *w, uint32_t v, unsigned width)
{
    unsigned pending = (w->n & 7u) + width;
    w->acc = (w->acc << width) | (v & ((1u << width) - 1u));
    w->n += width;
    while (pending >= 8u) {
        pending -= 8u;
        w->b[(w->n - pending) / 8u - 1u] = (uint8_t)(w->acc >> pending);
    }
    w->acc &= (UINT64_C(1) << pending) - 1u;
}

/* the last (n & 7) bits, still in acc: bit i of them from the most significant */
static unsigned tail_bit(const bitbuf_t *w, unsigned i)
{
    return (unsigned)(w->acc >> ((w->n & 7u) - 1u - i)) & 1u;
}

static uint16_t wire_bits(const hcx_frame_t *f)
{
    bitbuf_t w;
    w.n = 0u;
    w.acc = 0u;
    const uint32_t id = f->can_id;
    const uint32_t remote = (id & BITS_RTR_FLAG) != 0u ? 1u : 0u;
    const uint32_t dlc = f->dlc > 8u ? 8u : f->dlc;
    if ((id & BITS_EFF_FLAG) != 0u) { /* SOF, base id, SRR, IDE; extended id, RTR, r1, r0, DLC */
        put_bits(&w, (((id >> 18) & 0x7FFu) << 2) | 3u, 14u);
        put_bits(&w, ((id & 0x3FFFFu) << 7) | (remote << 6) | dlc, 25u);
    } else { /* SOF, id, RTR, IDE, r0, DLC */
        put_bits(&w, ((id & 0x7FFu) << 7) | (remote << 6) | dlc, 19u);
    }
    if (remote == 0u) {
        for (unsigned b = 0u; b < dlc; ++b) {
            put_bits(&w, f->data[b], 8u);
        }
    }
    uint32_t crc = 0u;
    for (unsigned i = 0u; i < w.n / 8u; ++i) {
        crc = ((crc << 8) & 0x7FFFu) ^ g_crc[((crc >> 7) ^ w.b[i]) & 0xFFu];
    }
    for (unsigned i = 0u; i < (w.n & 7u); ++i) {
        crc = crc_bit(crc, tail_bit(&w, i));
    }
    put_bits(&w, crc, 15u);
    unsigned s = 4u; /* a run of one recessive bit: SOF starts its own */
    unsigned stuffed = 0u;
    for (unsigned i = 0u; i < w.n / 8u; ++i) {
        stuffed += g_stuffed[s][w.b[i]];
        s = g_next[s][w.b[i]];
    }
    for (unsigned i = 0u; i < (w.n & 7u); ++i) {
        stuffed += stuff_bit(&s, tail_bit(&w, i));
    }
    return (uint16_t)(w.n + stuffed + BITS_TAIL);
}

uint16_t hcx_wire_bits(const hcx_frame_t *f)
{
    pthread_once(&g_once, build_tables);
    return wire_bits(f);
}

uint64_t hcx_block_bits(const hcx_frame_t *f, size_t n, uint16_t *out)
{
    pthread_once(&g_once, build_tables);
    uint64_t total = 0u;
    for (size_t i = 0u; i < n; ++i) {
        const uint16_t b = (f[i].can_id & BITS_ERR_FLAG) != 0u ? 0u : wire_bits(&f[i]);
        if (out != NULL) {
            out[i] = b;
        }
        total += b;
    }
    return total;
}

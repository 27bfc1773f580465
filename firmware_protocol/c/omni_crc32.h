/* omni_crc32.h -- CRC-32 as zlib computes it (IEEE 802.3: polynomial 0x04C11DB7 reflected = 0xEDB88320,
 * initial value 0xFFFFFFFF, input and output reflected, final xor 0xFFFFFFFF).  The CRC of every
 * omnistream table (OMNI_TABLE_CRC32, the .bin header) is this CRC over the int16 payload as
 * little-endian bytes, row-major.
 *
 * Check value: omni_crc32(the 9 ASCII bytes "123456789") == OMNI_CRC32_CHECK (0xCBF43926).
 *
 * Hand-written (not generated).  C99 (also valid C++), header-only, no allocation, no floating point,
 * bitwise (no lookup table: ~60 bytes of code on a Cortex-M4; about 8 shifts per byte, ~5 ms for a
 * 64 KB table at 100 MHz -- a boot-time check).  Pure functions: any context, an ISR included.
 *
 * Incremental use (a table read from flash or a file in chunks):
 *     uint32_t crc = OMNI_CRC32_INIT;
 *     crc = omni_crc32_update(crc, chunk, len);   ... repeated ...
 *     crc = omni_crc32_final(crc);
 *
 * Hardware CRC units are often NOT this CRC.  The STM32 CRC peripheral, for one, uses the same
 * polynomial and initial value but feeds 32-bit words most-significant bit first, does not reflect
 * and does not xor the result: its raw result differs from zlib's.  To get the zlib value from it:
 *   - STM32F0/F3/F7/L4/G4/H7 (programmable unit): CRC_INIT = 0xFFFFFFFF, REV_IN = 01 (reverse bits
 *     by byte) or 11 (by word), REV_OUT = 1, feed the bytes in memory order, then xor the result
 *     with 0xFFFFFFFF;
 *   - STM32F1/F2/F4 (fixed unit, 32-bit words only): feed __RBIT(word) of each little-endian word,
 *     take __RBIT(result) ^ 0xFFFFFFFF, and finish a payload whose length is not a multiple of 4
 *     (rows x wheels odd) with omni_crc32_update() in software, starting from
 *     __RBIT(result) (the reflected running value, before the final xor).
 * Whatever unit is used, check it at boot against OMNI_CRC32_CHECK on "123456789".
 */
#ifndef OMNI_CRC32_H
#define OMNI_CRC32_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define OMNI_CRC32_INIT 0xFFFFFFFFu      /* running value before the first byte */
#define OMNI_CRC32_CHECK 0xCBF43926u     /* omni_crc32 of the ASCII bytes "123456789" */

/* The running CRC after `len` more bytes (start from OMNI_CRC32_INIT). */
static inline uint32_t omni_crc32_update(uint32_t crc, const uint8_t *data, size_t len)
{
    for (size_t i = 0; i < len; ++i) {
        crc ^= data[i];
        for (int bit = 0; bit < 8; ++bit) {
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
        }
    }
    return crc;
}

/* The CRC-32 of a finished running value. */
static inline uint32_t omni_crc32_final(uint32_t crc)
{
    return crc ^ 0xFFFFFFFFu;
}

/* The CRC-32 of `len` bytes (zlib.crc32(data)). */
static inline uint32_t omni_crc32(const uint8_t *data, size_t len)
{
    return omni_crc32_final(omni_crc32_update(OMNI_CRC32_INIT, data, len));
}

/* The running CRC after `count` int16 values, each as two little-endian bytes, whatever the CPU's
 * byte order (the table payload's serialisation). */
static inline uint32_t omni_crc32_update_i16le(uint32_t crc, const int16_t *values, size_t count)
{
    for (size_t i = 0; i < count; ++i) {
        uint16_t bits = (uint16_t)values[i];
        uint8_t le[2];
        le[0] = (uint8_t)(bits & 0xFFu);
        le[1] = (uint8_t)(bits >> 8);
        crc = omni_crc32_update(crc, le, 2u);
    }
    return crc;
}

#ifdef __cplusplus
}
#endif

#endif /* OMNI_CRC32_H */

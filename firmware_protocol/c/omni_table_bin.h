/* omni_table_bin.h -- reader of the omnistream table blob (`omnistream export --format bin`).
 *
 * Layout, little-endian:
 *     offset size  field
 *     0      4     magic "OMNT"
 *     4      2     u16 format version (OMNI_TABLE_BIN_VERSION)
 *     6      2     u16 wheels (1..OMNI_TABLE_BIN_MAX_WHEELS)
 *     8      4     u32 rows (>= 1)
 *     12     4     u32 rate in mHz (> 0)
 *     16     4     f32 scale, rad/s at the motor per LSB (finite, > 0)
 *     20     4     u32 CRC-32 (zlib/IEEE, omni_crc32.h) of the payload
 *     24     2 x rows x wheels  int16 payload, row-major (row k plays at firmware tick k)
 *
 * Two ways to use it:
 *   - the whole blob in memory (flash, a file read into RAM): omni_table_bin_parse() checks
 *     everything, then omni_table_bin_value() reads a value (any alignment, any CPU byte order);
 *   - streamed (an SD card, a flash chip, a link): omni_table_bin_parse_header() on the first
 *     OMNI_TABLE_BIN_HEADER_SIZE bytes, omni_table_bin_payload_size(), then the CRC over the
 *     payload chunks with omni_crc32_update() and a comparison with hdr.crc32.
 * Before playing, compare wheels, rate_mhz and scale with what the firmware was built for.
 *
 * Hand-written (not generated).  C99 (also valid C++), header-only, no allocation, no floating point
 * arithmetic (the scale is returned as its IEEE-754 bits and as a float copied from them).  Pure
 * functions: any context.
 */
#ifndef OMNI_TABLE_BIN_H
#define OMNI_TABLE_BIN_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "omni_crc32.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OMNI_TABLE_BIN_VERSION 1u
#define OMNI_TABLE_BIN_HEADER_SIZE 24u
#ifndef OMNI_TABLE_BIN_MAX_WHEELS
#define OMNI_TABLE_BIN_MAX_WHEELS 8u   /* the native protocol's limit; define it before the include to change */
#endif

/* Results of the parse functions (0 = accepted). */
#define OMNI_TABLE_BIN_OK 0
#define OMNI_TABLE_BIN_SHORT 1      /* fewer bytes than the header */
#define OMNI_TABLE_BIN_MAGIC 2      /* not "OMNT" */
#define OMNI_TABLE_BIN_BAD_VERSION 3
#define OMNI_TABLE_BIN_BAD_WHEELS 4
#define OMNI_TABLE_BIN_BAD_ROWS 5
#define OMNI_TABLE_BIN_BAD_RATE 6
#define OMNI_TABLE_BIN_BAD_SCALE 7  /* zero, negative, infinite or NaN */
#define OMNI_TABLE_BIN_SIZE 8       /* the length is not header + 2 x rows x wheels */
#define OMNI_TABLE_BIN_CRC 9        /* the payload does not match the header's CRC-32 */

typedef struct {
    uint16_t version;
    uint16_t wheels;
    uint32_t rows;
    uint32_t rate_mhz;
    uint32_t scale_bits;        /* the f32 scale's IEEE-754 bits */
    float scale_radps_per_lsb;  /* the same value (copied, not computed) */
    uint32_t crc32;
    const uint8_t *payload;     /* set by omni_table_bin_parse (NULL after parse_header) */
} omni_table_bin_t;

static inline uint16_t omni_table_bin_u16(const uint8_t *p)
{
    return (uint16_t)((unsigned)p[0] | ((unsigned)p[1] << 8));
}

static inline uint32_t omni_table_bin_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

/* Parse and check the 24-byte header (`len` = bytes available, at least the header). */
static inline int omni_table_bin_parse_header(const uint8_t *data, size_t len, omni_table_bin_t *hdr)
{
    if (len < OMNI_TABLE_BIN_HEADER_SIZE) {
        return OMNI_TABLE_BIN_SHORT;
    }
    if (data[0] != 'O' || data[1] != 'M' || data[2] != 'N' || data[3] != 'T') {
        return OMNI_TABLE_BIN_MAGIC;
    }
    hdr->version = omni_table_bin_u16(data + 4);
    hdr->wheels = omni_table_bin_u16(data + 6);
    hdr->rows = omni_table_bin_u32(data + 8);
    hdr->rate_mhz = omni_table_bin_u32(data + 12);
    hdr->scale_bits = omni_table_bin_u32(data + 16);
    memcpy(&hdr->scale_radps_per_lsb, &hdr->scale_bits, sizeof hdr->scale_radps_per_lsb);
    hdr->crc32 = omni_table_bin_u32(data + 20);
    hdr->payload = NULL;
    if (hdr->version != OMNI_TABLE_BIN_VERSION) {
        return OMNI_TABLE_BIN_BAD_VERSION;
    }
    if (hdr->wheels < 1u || hdr->wheels > OMNI_TABLE_BIN_MAX_WHEELS) {
        return OMNI_TABLE_BIN_BAD_WHEELS;
    }
    if (hdr->rows < 1u) {
        return OMNI_TABLE_BIN_BAD_ROWS;
    }
    if (hdr->rate_mhz == 0u) {
        return OMNI_TABLE_BIN_BAD_RATE;
    }
    /* > 0 and finite: sign bit clear, not all-zero, exponent not all ones */
    if ((hdr->scale_bits & 0x80000000u) != 0u || hdr->scale_bits == 0u
        || (hdr->scale_bits & 0x7F800000u) == 0x7F800000u) {
        return OMNI_TABLE_BIN_BAD_SCALE;
    }
    return OMNI_TABLE_BIN_OK;
}

/* Payload bytes the header promises (2 x rows x wheels), or 0 when that does not fit a size_t. */
static inline size_t omni_table_bin_payload_size(const omni_table_bin_t *hdr)
{
    size_t per_row = (size_t)hdr->wheels * 2u;
    if ((size_t)hdr->rows > ((size_t)-1 - OMNI_TABLE_BIN_HEADER_SIZE) / per_row) {
        return 0u;
    }
    return (size_t)hdr->rows * per_row;
}

/* Parse and check a whole blob of `len` bytes: header, exact length, CRC-32.  On OMNI_TABLE_BIN_OK
 * hdr->payload points at the first value inside `data`. */
static inline int omni_table_bin_parse(const uint8_t *data, size_t len, omni_table_bin_t *hdr)
{
    int status = omni_table_bin_parse_header(data, len, hdr);
    size_t size;
    if (status != OMNI_TABLE_BIN_OK) {
        return status;
    }
    size = omni_table_bin_payload_size(hdr);
    if (size == 0u || len - OMNI_TABLE_BIN_HEADER_SIZE != size) {
        return OMNI_TABLE_BIN_SIZE;
    }
    if (omni_crc32(data + OMNI_TABLE_BIN_HEADER_SIZE, size) != hdr->crc32) {
        return OMNI_TABLE_BIN_CRC;
    }
    hdr->payload = data + OMNI_TABLE_BIN_HEADER_SIZE;
    return OMNI_TABLE_BIN_OK;
}

/* The value of `wheel` in `row` of a parsed blob (no bounds check: row < rows, wheel < wheels). */
static inline int16_t omni_table_bin_value(const omni_table_bin_t *hdr, uint32_t row, unsigned wheel)
{
    const uint8_t *p = hdr->payload + ((size_t)row * hdr->wheels + wheel) * 2u;
    uint16_t bits = omni_table_bin_u16(p);
    int16_t value;
    memcpy(&value, &bits, sizeof value);   /* two's complement bits, no implementation-defined cast */
    return value;
}

/* A name for a parse result, for logs. */
static inline const char *omni_table_bin_error_name(int status)
{
    static const char *const names[] = {"ok", "short", "magic", "version", "wheels", "rows",
                                        "rate", "scale", "size", "crc"};
    return (status >= 0 && status <= OMNI_TABLE_BIN_CRC) ? names[status] : "unknown";
}

#ifdef __cplusplus
}
#endif

#endif /* OMNI_TABLE_BIN_H */

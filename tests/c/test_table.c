/* Firmware-side check of an exported omnistream table header (omnistream export --format c-header).
 *
 * Built by tests/test_dumps.py with
 *   gcc -std=c99 -Wall -Wextra -Werror -I DIR tests/c/test_table.c
 * where DIR holds the header as omni_table.h.  Recomputes the CRC-32
 * (zlib/IEEE, reflected polynomial 0xEDB88320) of omni_table serialised as
 * int16 little-endian, row-major, and compares it with OMNI_TABLE_CRC32.
 * Prints a summary line the test compares with Python's view of the table, then
 * the header's own CRC routine on the check string and on the table (for zlib).
 * Exit status 0 when every check holds, 1 otherwise.
 */
#include <stdint.h>
#include <stdio.h>

#define OMNI_TABLE_IMPLEMENTATION /* this file holds the one definition of omni_table */
#include "omni_table.h"

static uint32_t crc32_update(uint32_t crc, uint8_t byte)
{
    int bit;
    crc ^= byte;
    for (bit = 0; bit < 8; ++bit) {
        crc = (crc & 1u) ? (crc >> 1) ^ 0xEDB88320u : crc >> 1;
    }
    return crc;
}

static uint32_t table_crc32(void)
{
    uint32_t crc = 0xFFFFFFFFu;
    long row;
    int wheel;
    for (row = 0; row < OMNI_TABLE_ROWS; ++row) {
        for (wheel = 0; wheel < OMNI_TABLE_WHEELS; ++wheel) {
            /* little-endian bytes of the two's-complement value, whatever the host order */
            uint16_t bits = (uint16_t)omni_table[row][wheel];
            crc = crc32_update(crc, (uint8_t)(bits & 0xFFu));
            crc = crc32_update(crc, (uint8_t)(bits >> 8));
        }
    }
    return crc ^ 0xFFFFFFFFu;
}

int main(void)
{
    int failures = 0;
    uint32_t crc = table_crc32();
    long long sum = 0;
    long row;
    int wheel;

    for (row = 0; row < OMNI_TABLE_ROWS; ++row) {
        for (wheel = 0; wheel < OMNI_TABLE_WHEELS; ++wheel) {
            sum += omni_table[row][wheel];
        }
    }
    if (crc != (uint32_t)OMNI_TABLE_CRC32) {
        fprintf(stderr, "CRC-32 mismatch: computed 0x%08lx, header says 0x%08lx\n",
                (unsigned long)crc, (unsigned long)OMNI_TABLE_CRC32);
        failures++;
    }
    if (sizeof omni_table != (size_t)OMNI_TABLE_ROWS * OMNI_TABLE_WHEELS * sizeof(int16_t)) {
        fprintf(stderr, "omni_table has %lu bytes, expected rows x wheels x 2\n",
                (unsigned long)sizeof omni_table);
        failures++;
    }
    printf("rows=%ld wheels=%d rate_mhz=%lu scale=%.9g protocol=%d crc=0x%08lx sum=%lld "
           "first=%d last=%d\n",
           (long)OMNI_TABLE_ROWS, OMNI_TABLE_WHEELS, (unsigned long)OMNI_TABLE_RATE_MHZ,
           (double)OMNI_TABLE_SCALE, OMNI_PROTOCOL_VERSION, (unsigned long)crc, sum,
           omni_table[0][0], omni_table[OMNI_TABLE_ROWS - 1][OMNI_TABLE_WHEELS - 1]);
    if (omni_table_check() != (crc == (uint32_t)OMNI_TABLE_CRC32)) {
        fprintf(stderr, "omni_table_check() disagrees with the independent CRC-32\n");
        failures++;
    }
    printf("routine check=0x%08lx table=0x%08lx\n",
           (unsigned long)omni_crc32((const uint8_t *)"123456789", 9u),
           (unsigned long)omni_table_crc32());
    return failures ? 1 : 0;
}

/* Reads a table blob with firmware_protocol/c/omni_table_bin.h.
 *
 *   test_table_bin FILE
 * Prints "ok version wheels rows rate_mhz scale_bits crc sum first last" (sum of all values) or
 * "error NAME"; exit 0 when accepted, 1 when refused, 2 when the file cannot be read.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "omni_table_bin.h"

int main(int argc, char **argv)
{
    static uint8_t data[1u << 20];
    omni_table_bin_t hdr;
    long long sum = 0;
    size_t len;
    uint32_t row;
    unsigned wheel;
    int status;
    FILE *f = argc > 1 ? fopen(argv[1], "rb") : NULL;

    if (f == NULL) {
        return 2;
    }
    len = fread(data, 1u, sizeof data, f);
    fclose(f);
    status = omni_table_bin_parse(data, len, &hdr);
    if (status != OMNI_TABLE_BIN_OK) {
        printf("error %s\n", omni_table_bin_error_name(status));
        return 1;
    }
    for (row = 0u; row < hdr.rows; ++row) {
        for (wheel = 0u; wheel < hdr.wheels; ++wheel) {
            sum += omni_table_bin_value(&hdr, row, wheel);
        }
    }
    printf("ok %u %u %lu %lu 0x%08lx 0x%08lx %lld %d %d\n", (unsigned)hdr.version,
           (unsigned)hdr.wheels, (unsigned long)hdr.rows, (unsigned long)hdr.rate_mhz,
           (unsigned long)hdr.scale_bits, (unsigned long)hdr.crc32, sum,
           omni_table_bin_value(&hdr, 0u, 0u),
           omni_table_bin_value(&hdr, hdr.rows - 1u, (unsigned)hdr.wheels - 1u));
    return 0;
}

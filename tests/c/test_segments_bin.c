/* Reads a bin-segments blob (omnistream export --format bin-segments) with omni_seg_bin_parse.
 *
 *   test_segments_bin FILE
 * Prints "ok version wheels rows rate_mhz scale_bits crc table_crc accel_step" and then one line per
 * tick (the values, wheel by wheel), or "error CODE" (OMNI_SEG_*); exit 0 when accepted, 1 when
 * refused, 2 when the file cannot be read.
 */
#include <stdint.h>
#include <stdio.h>

#include "omni_segments.h"

int main(int argc, char **argv)
{
    static uint32_t blob[1u << 18];   /* 1 MB, 32-bit aligned */
    omni_seg_bin_t hdr;
    omni_seg_state_t s;
    int16_t v[OMNI_SEG_MAX_WHEELS];
    size_t len;
    int status;
    FILE *f = argc > 1 ? fopen(argv[1], "rb") : NULL;

    if (f == NULL) {
        return 2;
    }
    len = fread(blob, 1u, sizeof blob, f);
    fclose(f);
    status = omni_seg_bin_parse(blob, len, &hdr, &s);
    if (status != OMNI_SEG_OK) {
        printf("error %d\n", status);
        return 1;
    }
    printf("ok %u %u %lu %lu 0x%08lx 0x%08lx 0x%08lx %u\n", (unsigned)hdr.version, (unsigned)hdr.wheels,
           (unsigned long)hdr.rows, (unsigned long)hdr.rate_mhz, (unsigned long)hdr.scale_bits,
           (unsigned long)hdr.crc32, (unsigned long)hdr.table_crc32, (unsigned)hdr.accel_step_lsb);
    while (omni_seg_next(&s, v)) {
        for (unsigned w = 0u; w < (unsigned)hdr.wheels; ++w) {
            printf(w ? " %d" : "%d", v[w]);
        }
        printf("\n");
    }
    return 0;
}

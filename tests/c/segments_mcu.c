/* A bare-metal firmware that plays an exported c-segments header: the figures of FIRMWARE.md
 * (flash, RAM) and, under QEMU, the proof that the evaluator runs right on the CPU itself.
 *
 * Built by tests/test_segments_mcu.py with arm-none-eabi-gcc -mcpu=cortex-m0 (or -m4) -mthumb -Os
 * -ffunction-sections -fdata-sections -nostdlib -T tests/c/segments_mcu.ld ... -lgcc: its own
 * vector table and reset handler, no C library.  Each feature sits behind one non-inlined wrapper
 * (fw_*), so `arm-none-eabi-nm -S` gives its code size.  With -DOMNI_SEMIHOSTING it reports over ARM
 * semihosting ("ok|bad output=0x... ticks=N") and exits (QEMU -semihosting: status 0 when ok).
 */
#include <stdbool.h>
#include <stdint.h>

#define OMNI_SEGMENTS_IMPLEMENTATION
#include "omni_segments_table.h"

#define NOINLINE __attribute__((noinline))

NOINLINE int fw_start(omni_seg_state_t *s) { return omni_segments_start(s); }
NOINLINE bool fw_next(omni_seg_state_t *s, int16_t *out) { return omni_seg_next(s, out); }
NOINLINE bool fw_check(void) { return omni_segments_check(); }
NOINLINE uint32_t fw_output_crc32(void) { return omni_segments_output_crc32(); }
NOINLINE void fw_player_start(omni_segments_player_t *p) { omni_segments_player_start(p, NULL); }
NOINLINE uint8_t fw_player_tick(omni_segments_player_t *p) { return omni_segments_player_tick(p); }
NOINLINE void fw_player_stop(omni_segments_player_t *p) { omni_segments_player_stop(p); }

static omni_seg_state_t evaluator;       /* the evaluator's RAM */
static omni_segments_player_t player;    /* the player's RAM (it holds an evaluator of its own) */
volatile int16_t omni_sink[OMNI_SEGMENTS_WHEELS];
volatile uint32_t omni_result;

#ifdef OMNI_SEMIHOSTING
static int semihost(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static char *put_hex(char *at, uint32_t value)
{
    *at++ = '0';
    *at++ = 'x';
    for (int shift = 28; shift >= 0; shift -= 4) {
        *at++ = "0123456789abcdef"[(value >> shift) & 0xFu];
    }
    return at;
}

static char *put_text(char *at, const char *text)
{
    while (*text != '\0') {
        *at++ = *text++;
    }
    return at;
}

static void report(bool ok, uint32_t output_crc, uint32_t ticks)
{
    static char line[96];
    char *at = put_text(line, ok ? "ok output=" : "bad output=");
    at = put_hex(at, output_crc);
    at = put_text(at, " ticks=");
    at = put_hex(at, ticks);
    *at++ = '\n';
    *at = '\0';
    (void)semihost(0x04, line);                                  /* SYS_WRITE0 */
    (void)semihost(0x18, (const void *)(ok ? 0x20026u : 0x20023u));  /* SYS_EXIT: application exit / error */
}
#endif

int main(void)
{
    int16_t out[OMNI_SEGMENTS_WHEELS];
    uint32_t ticks = 0u, crc = OMNI_CRC32_INIT, output_crc;
    bool ok = fw_check() && fw_start(&evaluator) == OMNI_SEG_OK;
    while (ok && fw_next(&evaluator, out)) {                  /* the evaluator, tick by tick */
        crc = omni_crc32_update_i16le(crc, out, (size_t)OMNI_SEGMENTS_WHEELS);
    }
    output_crc = omni_crc32_final(crc);
    ok = ok && output_crc == OMNI_SEGMENTS_OUTPUT_CRC32 && fw_output_crc32() == output_crc;
    fw_player_start(&player);                                 /* the player, ramp-out included */
    while (fw_player_tick(&player) != OMNI_TABLE_PLAYER_DONE) {
        for (unsigned w = 0u; w < (unsigned)OMNI_SEGMENTS_WHEELS; ++w) {
            omni_sink[w] = player.out_lsb[w];
        }
        if (++ticks == 0xFFFFFFFFu) {
            fw_player_stop(&player);
        }
    }
    omni_result = ok ? 1u : 0u;
#ifdef OMNI_SEMIHOSTING
    report(ok, output_crc, ticks);
#endif
    return ok ? 0 : 1;
}

/* ---- startup: vector table and reset handler (no C library) ---- */
extern uint32_t omni_data_start, omni_data_end, omni_data_load, omni_bss_start, omni_bss_end,
    omni_stack_top;
void omni_reset(void);

void omni_reset(void)
{
    uint32_t *src = &omni_data_load;
    for (uint32_t *dst = &omni_data_start; dst < &omni_data_end;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &omni_bss_start; dst < &omni_bss_end;) {
        *dst++ = 0u;
    }
    (void)main();
    for (;;) {
    }
}

typedef struct {
    uint32_t *stack_top;
    void (*reset)(void);
} omni_vectors_t;

__attribute__((section(".vectors"), used)) static const omni_vectors_t omni_vectors = {
    &omni_stack_top, omni_reset,
};

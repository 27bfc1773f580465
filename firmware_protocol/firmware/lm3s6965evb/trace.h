/* trace.h -- the trace port (UART1): what the firmware applied at every tick, as 16-byte records,
 * and the host's commands.  This is test equipment, not part of the receiver: on a robot the same
 * tick would drive the motors, and a firmware without a spare UART drops this file.
 *
 * Records, little-endian, 16 bytes each (firmware_protocol/qemu_records.py reads them):
 *   TICK  A1 state seq:u16 tick:u32 w0..w3:i16    one per tick: the applied output, LSB
 *   MORE  A2 00 0000  tick:u32 w4..w7:i16          after TICK when there are more than 4 wheels
 *   BOOT  B0 version wheels modes rate_mhz:u32 boot_id:u32 accel_step:u16 values:u8 00
 *   VALUE C0 first total 00 v[first..first+2]:u32  the final counters, 3 per record
 *   END   E0 state 0000 ticks:u32 0...             after the last VALUE record
 * Host commands (UART1 RX): 'H' tick:u32 -- halt before that tick runs (0: at the next one); the
 * firmware then sends the records still queued, the VALUE records and END, and stops ticking.
 */
#ifndef TRACE_H
#define TRACE_H

#include <stdint.h>

#define TRACE_VERSION 1u
#define TRACE_RECORD_BYTES 16u
#define TRACE_RECORDS 512u   /* RAM ring: 8 KB, half a second at 1 kHz before a record is dropped */

typedef struct {
    uint8_t wheels, modes;
    uint16_t accel_step_lsb;
    uint32_t rate_mhz, boot_id;
    uint8_t values;          /* count of the final counters */
} trace_boot_t;

void trace_init(uint32_t baud, const trace_boot_t *boot);           /* before the tick starts */
void trace_tick(uint32_t tick, uint8_t state, uint16_t seq, const int16_t *wheel_lsb);  /* tick */
int trace_halt_due(uint32_t tick);                                   /* tick */
void trace_flush(void);     /* idle loop: sends the queued records */
int trace_pending(void);    /* records queued */
int trace_halted(void);
void trace_final(const uint32_t *values, unsigned count, uint8_t state, uint32_t ticks);  /* idle */
uint32_t trace_dropped(void);

#endif /* TRACE_H */

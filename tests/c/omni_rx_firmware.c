/* A minimal firmware built on omni_receiver.h, as an MCU project would use it: the receive ISRs
 * feed the receiver, the control tick runs it and drives the motors from the snapshot.  Compiled
 * by tests/test_receiver_builds.py for the host (C99, C++17, -m32) and for a Cortex-M4, where
 * arm-none-eabi-size on the object gives the receiver's flash (text) and RAM (bss). */
#define OMNI_RECEIVER_IMPLEMENTATION /* the one file of the firmware that holds the receiver */
#include "omni_receiver.h"

static omni_rx_t receiver;
volatile int16_t motor_setpoint_lsb[OMNI_MAX_WHEELS];

void firmware_init(void);
uint16_t board_boot_id(void); /* the board's: a hardware RNG, or a boot counter in backup RAM */
void can_rx_isr(uint32_t id, bool extended, bool remote, uint8_t dlc, const uint8_t *data);
void uart_rx_isr(const uint8_t *bytes, size_t len);
void control_tick(const int16_t *measured_lsb);
uint32_t can_tx_frame(uint32_t *id, uint8_t *dlc, uint8_t data[8]);
size_t uart_tx_frame(uint8_t *buf, size_t cap);

void firmware_init(void)
{
    omni_rx_config_t cfg;
    cfg.wheels = 3u;
    cfg.base_id = OMNI_DEFAULT_BASE_ID;
    cfg.accel_step_lsb = 40u;
    cfg.rate_mhz = 1000000uL;
    cfg.scale_radps_per_lsb = OMNI_DEFAULT_SCALE_RADPS_PER_LSB;
    cfg.modes = OMNI_MODE_LIVE | OMNI_MODE_BUFFERED;
    cfg.boot_id = board_boot_id();
    omni_rx_init(&receiver, &cfg);
}

void can_rx_isr(uint32_t id, bool extended, bool remote, uint8_t dlc, const uint8_t *data)
{
    omni_rx_feed_can(&receiver, id, extended, remote, dlc, data);
}

void uart_rx_isr(const uint8_t *bytes, size_t len)
{
    omni_rx_feed_serial(&receiver, bytes, len);
}

void control_tick(const int16_t *measured_lsb)
{
    omni_rx_output_t out;
    uint32_t ids[2];
    uint8_t data[2][8];
    uint8_t frame[OMNI_SERIAL_MAX_FRAME];
    unsigned i;
    omni_rx_tick(&receiver);
    omni_rx_snapshot(&receiver, &out);
    for (i = 0u; i < OMNI_MAX_WHEELS; ++i) {
        motor_setpoint_lsb[i] = out.wheel_lsb[i];
    }
    (void)omni_rx_feedback_can(&receiver, measured_lsb, ids, data);
    (void)omni_rx_feedback_serial(&receiver, measured_lsb, frame);
    omni_rx_report_errors(&receiver, 0u);
}

uint32_t can_tx_frame(uint32_t *id, uint8_t *dlc, uint8_t data[8])
{
    return omni_rx_poll_can_tx(&receiver, id, dlc, data) ? 1u : 0u;
}

size_t uart_tx_frame(uint8_t *buf, size_t cap)
{
    return omni_rx_poll_serial_tx(&receiver, buf, cap);
}

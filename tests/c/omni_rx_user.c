/* A file of a firmware that uses the receiver without holding its definition (the declarations of
 * omni_receiver.h only); linked with omni_rx_impl.c.  Prints the state after a live row at seq 0. */
#include <stdio.h>

#include "omni_receiver.h"

static omni_rx_t rx;

int main(void)
{
    omni_rx_config_t cfg = {3u, OMNI_DEFAULT_BASE_ID, 40u, 1000000uL, 0.01f, OMNI_MODE_LIVE, 0x1234u};
    omni_serial_setpoint_t row = {0u, OMNI_FLAG_ENABLE, 3u, {100, -100, 50, 0, 0, 0, 0, 0}};
    omni_rx_output_t out;
    uint8_t frame[OMNI_SERIAL_MAX_FRAME];
    omni_rx_init(&rx, &cfg);
    omni_rx_feed_serial(&rx, frame, omni_serial_pack_setpoint(frame, &row));
    omni_rx_tick(&rx);
    omni_rx_snapshot(&rx, &out);
    printf("%s %d\n", omni_rx_state_name(out.state), out.wheel_lsb[0]);
    return 0;
}

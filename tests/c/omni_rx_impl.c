/* The one definition of the receiver in a program of several files (tests/test_receiver_builds.py
 * links it with omni_rx_user.c): this file only compiles the implementation. */
#define OMNI_RECEIVER_IMPLEMENTATION
#include "omni_receiver.h"

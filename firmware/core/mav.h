/*
 * mav.h - the generated MAVLink dialect (protocol/pivot.xml) as the core
 * includes it. Include this, never pivot/mavlink.h, from core files.
 *
 * The MAVLink C library keeps each channel's parser state and transmit
 * sequence in a function-local static of a static inline helper, which gives
 * every translation unit its own copy. The app is split over several files
 * that all send on MAVLINK_COMM_0, so the two accessors are declared here and
 * defined once (app_mavlink.c): one sequence counter, one parser per channel.
 */
#ifndef PIVOT_MAV_H
#define PIVOT_MAV_H

#include <stdint.h>

#include "mavlink_types.h"

#define MAVLINK_GET_CHANNEL_STATUS
#define MAVLINK_GET_CHANNEL_BUFFER
mavlink_status_t *mavlink_get_channel_status(uint8_t chan);
mavlink_message_t *mavlink_get_channel_buffer(uint8_t chan);

#include "pivot/mavlink.h"

#endif

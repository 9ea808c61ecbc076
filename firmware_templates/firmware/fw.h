/*
 * fw.h - the firmware object and the seams between its layers.
 *
 *   hal_*      : board services (POSIX here: UDP/AF_CAN sockets, clocks). hal.h
 *   fw_link_*  : one bus codec (link_can.c or link_mavlink.c), chosen at build time
 *   fw_core_*  : lockstep rules and watchdog, bus independent. fw_core.h
 *   fw_main    : the loop a board runs. fw_main.c
 */
#ifndef FW_H
#define FW_H

#include <stddef.h>
#include <stdint.h>
#include "fw_core.h"

typedef struct {
    uint32_t deadline_ms;      /* failsafe deadline in simulated time */
    uint32_t wall_deadline_ms; /* 0: off (lockstep); else failsafe when no SYNC for this wall time */
    uint32_t heartbeat_ms;     /* wall-clock heartbeat period when idle */
    int sign;                  /* MAVLink2 signing with the fixed SITL key */
    /* MAVLink2 signing clock (10 us units since 2015-01-01 00:00:00 UTC, the signing spec's):
       the value at start, and what advances it. Never goes backwards. */
    uint64_t sign_timestamp;
    int sign_wall_clock;       /* 1: start + wall time since boot; 0: start + simulated time */
} fw_options_t;

typedef struct {
    fw_core_t core;
    fw_options_t opt;
    uint8_t heartbeat;
    uint8_t last_seq;
    uint32_t last_sync_wall_ms;
    uint32_t last_heartbeat_wall_ms;
    uint32_t frames_sent;
} fw_t;

void fw_init(fw_t *fw, const fw_options_t *opt);
/* One received datagram/frame (struct can_frame bytes or MAVLink bytes). Never trusts its input. */
void fw_link_rx(fw_t *fw, const uint8_t *buf, size_t len);
/* Send COMMAND + status for the exchange the core just closed. */
void fw_link_send_reply(fw_t *fw);
/* Periodic heartbeat/status, also used by the wall-clock failsafe. */
void fw_link_heartbeat(fw_t *fw);
void fw_link_init(fw_t *fw);
/* Called by the link when a SYNC arrives (wall clock bookkeeping for the watchdog). */
void fw_on_sync(fw_t *fw);
/* The loop: returns when the HAL reports a stop request. */
int fw_main_loop(fw_t *fw);

#endif

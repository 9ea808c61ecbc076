/*
 * hal.h - what the firmware needs from a board. The POSIX HAL (hal_posix.c) implements it with a
 * datagram socket (UDP loopback carrying struct can_frame bytes, AF_CAN raw, or MAVLink over UDP);
 * a microcontroller HAL would wrap its CAN peripheral or UART the same way.
 */
#ifndef HAL_H
#define HAL_H

#include <stddef.h>
#include <stdint.h>

/* Receive one frame/datagram into buf. Returns its length, 0 on timeout, -1 on a stop request. */
int hal_recv(uint8_t *buf, size_t cap, int timeout_ms);
/* Send one frame/datagram to the bus peer. Returns 0 on success. */
int hal_send(const uint8_t *buf, size_t len);
/* Send telemetry to an optional ground station (MAVLink); no-op when none is configured. */
void hal_send_gcs(const uint8_t *buf, size_t len);
/* Monotonic wall-clock milliseconds (watchdog when the simulator goes silent). */
uint32_t hal_millis(void);

#endif

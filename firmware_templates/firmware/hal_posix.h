/* hal_posix.h - configuration of the POSIX SITL HAL (see hal_posix.c). */
#ifndef HAL_POSIX_H
#define HAL_POSIX_H

#include <stdint.h>

typedef struct {
    int socketcan;         /* 1: AF_CAN on `channel`; 0: UDP loopback */
    const char *channel;   /* e.g. "vcan0" */
    uint16_t local_port;   /* 0: ephemeral, printed as "READY udp <port>" */
    uint16_t remote_port;  /* the simulator's port; 0: answer the last sender */
    uint16_t gcs_port;     /* optional ground station telemetry port (MAVLink) */
} hal_posix_config_t;

int hal_posix_open(const hal_posix_config_t *cfg);

#endif

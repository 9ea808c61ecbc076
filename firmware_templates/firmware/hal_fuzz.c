/* hal_fuzz.c - a HAL with no outside world, for the libFuzzer target: sends go nowhere. */
#include "hal.h"

static uint32_t s_ms;

int hal_recv(uint8_t *buf, size_t cap, int timeout_ms)
{
    (void)buf;
    (void)cap;
    (void)timeout_ms;
    return -1;
}

int hal_send(const uint8_t *buf, size_t len)
{
    (void)buf;
    (void)len;
    return 0;
}

void hal_send_gcs(const uint8_t *buf, size_t len)
{
    (void)buf;
    (void)len;
}

uint32_t hal_millis(void)
{
    return s_ms += 7u;
}

/*
 * fw_main.c - the firmware main loop, the same on a board and in SITL: receive, decode, let the
 * core close exchanges, answer, heartbeat, watchdog. Nothing here knows which bus it is on.
 */
#include <string.h>
#include "fw.h"
#include "hal.h"

void fw_init(fw_t *fw, const fw_options_t *opt)
{
    memset(fw, 0, sizeof *fw);
    fw->opt = *opt;
    fw_core_init(&fw->core, opt->deadline_ms);
    fw->last_sync_wall_ms = hal_millis();
    fw->last_heartbeat_wall_ms = fw->last_sync_wall_ms;
    fw_link_init(fw);
}

void fw_on_sync(fw_t *fw)
{
    fw->last_sync_wall_ms = hal_millis();
}

int fw_main_loop(fw_t *fw)
{
    static uint8_t buf[2048];
    fw_link_heartbeat(fw);
    for (;;) {
        uint32_t now;
        int n = hal_recv(buf, sizeof buf, 20);
        if (n < 0) {
            return 0;
        }
        if (n > 0) {
            fw_link_rx(fw, buf, (size_t)n);
        }
        now = hal_millis();
        if (fw->opt.wall_deadline_ms && fw->core.have_frame &&
            (uint32_t)(now - fw->last_sync_wall_ms) >= fw->opt.wall_deadline_ms) {
            if (fw_core_force_failsafe(&fw->core)) {
                fw_link_send_reply(fw); /* zero velocity now, not at the next heartbeat */
            }
        }
        if (fw->opt.heartbeat_ms && (uint32_t)(now - fw->last_heartbeat_wall_ms) >= fw->opt.heartbeat_ms) {
            fw->last_heartbeat_wall_ms = now;
            fw_link_heartbeat(fw);
        }
    }
}

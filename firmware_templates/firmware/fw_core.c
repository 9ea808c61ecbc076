/*
 * fw_core.c - lockstep rules and watchdog; see fw_core.h. Mirrored by hil/core_model.py: change both.
 */
#include <string.h>
#include "fw_core.h"
#include "fw_quant.h"
#include "controller.h"

#if CONTROLLER_NUM_INPUTS != FW_NUM_INPUTS
#error "controller input width differs from the sensor layout the firmware was built for"
#endif
#if CONTROLLER_NUM_OUTPUTS < 2
#error "the rover firmware needs two controller outputs (v, omega)"
#endif

static void clear_staging(fw_core_t *c)
{
    memset(c->have, 0, sizeof c->have);
    c->have_count = 0;
}

void fw_core_init(fw_core_t *c, uint32_t deadline_ms)
{
    memset(c, 0, sizeof *c);
    c->deadline_ms = deadline_ms;
    c->state = FW_STATE_BOOT;
    c->mode = FW_MODE_BOOT;
    controller_reset();
}

void fw_core_malformed(fw_core_t *c)
{
    c->malformed++;
}

void fw_core_part(fw_core_t *c, uint32_t part, uint32_t key, uint32_t first, const double *vals, uint32_t n)
{
    fw_core_part2(c, part, key, first, vals, n, 0u, vals, 0u);
}

void fw_core_part2(fw_core_t *c, uint32_t part, uint32_t key, uint32_t first, const double *vals, uint32_t n,
                   uint32_t first2, const double *vals2, uint32_t n2)
{
    uint32_t i;
    if (part >= FW_NUM_PARTS || first > FW_NUM_INPUTS || n > FW_NUM_INPUTS - first || first2 > FW_NUM_INPUTS ||
        n2 > FW_NUM_INPUTS - first2) {
        c->malformed++;
        return;
    }
    if (c->have_count > 0 && key != c->staging_key) {
        c->stale += c->have_count; /* a partial set of another exchange is abandoned */
        clear_staging(c);
    }
    c->staging_key = key;
    if (c->have[part]) {
        c->duplicates++;
        return;
    }
    for (i = 0; i < n; i++) {
        c->staging[first + i] = vals[i];
    }
    for (i = 0; i < n2; i++) {
        c->staging[first2 + i] = vals2[i];
    }
    c->have[part] = 1;
    c->have_count++;
}

int fw_core_sync(fw_core_t *c, uint32_t frame, uint32_t time_ms, uint32_t expected_key)
{
    int complete;
    if (c->have_frame && frame == c->last_frame) {
        c->duplicates++;
        return 0; /* a repeated frame never steps the controller twice */
    }
    if (c->have_frame && frame < c->last_frame) {
        /* counter went backwards: the simulator restarted; start over like a fresh boot */
        c->restarts++;
        controller_reset();
        c->ever_complete = 0;
        c->boot_ms = time_ms;
        c->state = FW_STATE_BOOT;
        c->cmd_v = 0.0;
        c->cmd_w = 0.0;
    } else if (c->have_frame && frame > c->last_frame + 1u) {
        c->gaps += frame - c->last_frame - 1u;
    }
    if (!c->have_frame) {
        c->boot_ms = time_ms;
    }
    c->have_frame = 1;
    c->last_frame = frame;
    c->now_ms = time_ms;
    c->syncs++;

    complete = c->have_count == FW_NUM_PARTS && c->staging_key == expected_key;
    if (!complete && c->have_count > 0) {
        c->stale += c->have_count;
    }
    if (complete) {
        double out[CONTROLLER_NUM_OUTPUTS];
        controller_activate(c->staging, out);
        c->activations++;
        c->cmd_v = fw_clip_unit(out[0]);
        c->cmd_w = fw_clip_unit(out[1]);
        c->mode = FW_MODE_FRESH;
        c->state = FW_STATE_OK;
        c->ever_complete = 1;
        c->last_complete_ms = time_ms;
    } else {
        uint32_t ref = c->ever_complete ? c->last_complete_ms : c->boot_ms;
        uint32_t age = time_ms - ref;
        if (age < c->deadline_ms) {
            c->mode = c->ever_complete ? FW_MODE_HOLD : FW_MODE_BOOT;
            if (!c->ever_complete) {
                c->cmd_v = 0.0;
                c->cmd_w = 0.0;
            }
        } else {
            c->mode = FW_MODE_FAILSAFE;
            c->cmd_v = 0.0;
            c->cmd_w = 0.0;
            if (c->state != FW_STATE_FAILSAFE) {
                c->failsafe_count++;
                c->state = FW_STATE_FAILSAFE;
            }
        }
    }
    clear_staging(c);
    return 1;
}

int fw_core_force_failsafe(fw_core_t *c)
{
    if (c->state == FW_STATE_FAILSAFE) {
        return 0;
    }
    c->mode = FW_MODE_FAILSAFE;
    c->cmd_v = 0.0;
    c->cmd_w = 0.0;
    c->failsafe_count++;
    c->state = FW_STATE_FAILSAFE;
    return 1;
}

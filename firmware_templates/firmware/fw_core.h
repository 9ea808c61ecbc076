/*
 * fw_core.h - the bus-independent heart of the rover firmware.
 *
 * Why it exists: the lockstep rules (frame counters, duplicate/gap/restart detection, sensor-set
 * assembly, watchdog failsafe) must be identical on every bus and on a real board, and must be
 * mirrored exactly by the Python reference model (hil/core_model.py). Keeping them here, away from
 * any codec or socket, makes that mirror small and the rules testable.
 *
 * Time is *simulated* time carried by the SYNC message: the simulator owns the clock.
 */
#ifndef FW_CORE_H
#define FW_CORE_H

#include <stdint.h>
#include "fw_layout.h"

#define FW_MODE_FRESH 0u    /* command computed from this exchange's complete sensor set */
#define FW_MODE_HOLD 1u     /* set incomplete, deadline not reached: last command repeated */
#define FW_MODE_FAILSAFE 2u /* no complete set within the deadline: zero velocity */
#define FW_MODE_BOOT 3u     /* no complete set yet since boot/restart: zero velocity */

#define FW_STATE_BOOT 0u
#define FW_STATE_OK 1u
#define FW_STATE_FAILSAFE 2u

typedef struct {
    uint32_t deadline_ms;
    /* sensor set being assembled, keyed by the parts' sequence key */
    double staging[FW_NUM_INPUTS];
    uint8_t have[FW_NUM_PARTS];
    uint32_t have_count;
    uint32_t staging_key;
    /* frame counter */
    int have_frame;
    uint32_t last_frame;
    uint32_t now_ms;
    /* watchdog */
    int ever_complete;
    uint32_t last_complete_ms;
    uint32_t boot_ms;
    uint8_t state;
    uint8_t mode;
    /* last command, already clipped to [-1, 1] */
    double cmd_v;
    double cmd_w;
    /* counters (saturating on the wire) */
    uint32_t malformed, gaps, duplicates, stale, restarts, failsafe_count, activations, syncs;
} fw_core_t;

void fw_core_init(fw_core_t *c, uint32_t deadline_ms);
/* A frame that failed length/CRC/id/content checks. */
void fw_core_malformed(fw_core_t *c);
/* A decoded sensor part: n values for inputs [first, first+n). */
void fw_core_part(fw_core_t *c, uint32_t part, uint32_t key, uint32_t first, const double *vals, uint32_t n);
/* One part whose inputs lie in two ranges, [first, first+n) and [first2, first2+n2): MAVLink's
 * ATTITUDE carries the heading and the tilt, which the layout keeps apart. One message stays one
 * part, so a repeated or late ATTITUDE is counted once, like every other message. */
void fw_core_part2(fw_core_t *c, uint32_t part, uint32_t key, uint32_t first, const double *vals, uint32_t n,
                   uint32_t first2, const double *vals2, uint32_t n2);
/* SYNC closes the exchange. Returns 1 when a command must be sent, 0 for a duplicate SYNC. */
int fw_core_sync(fw_core_t *c, uint32_t frame, uint32_t time_ms, uint32_t expected_key);
/* Wall-clock watchdog of a board whose simulator/bus went silent. Returns 1 when it just engaged. */
int fw_core_force_failsafe(fw_core_t *c);

#endif

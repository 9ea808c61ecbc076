/*
 * link_mavlink.c - the MAVLink 2 codec of the rover firmware (headers generated at build time by
 * pymavlink's mavgen from the common.xml that ships in pymavlink).
 *
 * Sensors arrive as standard messages where they exist, the rest as NAMED_VALUE_* (docs/sitl.md):
 *   OBSTACLE_DISTANCE (body FRD, several messages with increment_f/angle_offset)  lidar
 *   ATTITUDE.yaw                                                                   heading sin/cos
 *   ATTITUDE.pitch, .roll (radians / FW_TILT_FULL_SCALE_RAD, clamped; tilt layouts) tilt pitch, roll
 *   NAMED_VALUE_INT "BEACONS" (left bits 0..14, right bits 16..30)                 beacons
 *   NAMED_VALUE_FLOAT "GOAL_DX", "GOAL_DY", "HAZARD"                               goal vector, hazard
 *   NAMED_VALUE_FLOAT "HOME_DX", "HOME_DY", "MSN_CLOCK", "TGT_LEFT"               on-board inputs (layouts with them)
 *   NAMED_VALUE_INT "SIM_SYNC" (value = frame counter)                             closes the exchange
 * Every sensor message carries the exchange's simulated time (time_usec / time_boot_ms), the key
 * that ties a set together. Replies, in one datagram: SET_POSITION_TARGET_LOCAL_NED (body frame,
 * velocity + yaw rate, as ArduPilot Rover in Guided mode takes it), NAMED_VALUE_INT counters and
 * "FW_MODE" last. HEARTBEAT as MAV_TYPE_GROUND_ROVER, with SYS_STATUS, to the peer and the GCS.
 */
#include <math.h>
#include <string.h>
#include "fw.h"
#include "fw_quant.h"
#include "hal.h"
#define FW_LAYOUT_TABLES
#include "fw_layout.h"
#include "common/mavlink.h"

#define FW_SYSID 1
#define FW_COMPID MAV_COMP_ID_AUTOPILOT1
#define FW_SIM_SYSID 51
#define FW_CHAN MAVLINK_COMM_0
/* ignore position, acceleration and yaw: use vx, vy, vz and yaw_rate */
#define FW_TYPE_MASK 0x05C7u
#define ROVER_MODE_HOLD 4u
#define ROVER_MODE_GUIDED 15u

static mavlink_signing_t s_signing;
static mavlink_signing_streams_t s_streams;
static uint32_t s_sign_boot_wall_ms;
/* The fixed SITL key: sha256("rover-toolkit-sitl"). Reproducible runs, not security. */
static const uint8_t s_key[32] = {
    0x6f, 0x7b, 0xc1, 0xb5, 0xff, 0x6d, 0xa3, 0x31, 0x26, 0xc2, 0x08, 0xcb, 0xa7, 0x9f, 0xc7, 0xf7,
    0x02, 0x9a, 0x4d, 0xbf, 0xe4, 0x05, 0x75, 0xb1, 0xbd, 0x9e, 0x05, 0x45, 0x89, 0x09, 0x14, 0x0b};

static uint8_t s_tx[1024];
static size_t s_tx_len;

static void put(const mavlink_message_t *m)
{
    if (s_tx_len + MAVLINK_MAX_PACKET_LEN <= sizeof s_tx) {
        s_tx_len += mavlink_msg_to_send_buffer(s_tx + s_tx_len, m);
    }
}

static void flush(fw_t *fw, int to_gcs)
{
    if (s_tx_len) {
        if (hal_send(s_tx, s_tx_len) == 0) {
            fw->frames_sent++;
        }
        if (to_gcs) {
            hal_send_gcs(s_tx, s_tx_len);
        }
    }
    s_tx_len = 0;
}

void fw_link_init(fw_t *fw)
{
    mavlink_status_t *st = mavlink_get_channel_status(FW_CHAN);
    memset(st, 0, sizeof *st);
    if (fw->opt.sign) {
        memset(&s_signing, 0, sizeof s_signing);
        memset(&s_streams, 0, sizeof s_streams);
        s_signing.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
        s_signing.link_id = 1;
        /* the signing spec: 10 us units since 2015-01-01, starting from the current time (or the
           last timestamp used), so a ground station whose own clock says "now" accepts the
           stream; a timestamp of 1 is over a minute old to every receiver and refused */
        s_signing.timestamp = fw->opt.sign_timestamp ? fw->opt.sign_timestamp : 1u;
        s_sign_boot_wall_ms = hal_millis();
        memcpy(s_signing.secret_key, s_key, sizeof s_key);
        st->signing = &s_signing;
        st->signing_streams = &s_streams;
    }
}

/* Advance the signing clock before a batch of messages is signed: the start plus the wall time
   since boot (a board, --realtime), and in lockstep (sign_wall_clock 0) the start plus the
   simulated time where that is later (lockstep usually runs ahead of the wall clock). Never
   behind the wall clock, so a ground station that joins late still accepts the stream; never
   backwards; the MAVLink library adds 1 per signed message and adopts larger received stamps. */
static void sign_clock(const fw_t *fw)
{
    uint64_t want, sim;
    if (!fw->opt.sign) {
        return;
    }
    want = fw->opt.sign_timestamp + (uint64_t)(uint32_t)(hal_millis() - s_sign_boot_wall_ms) * 100u;
    if (!fw->opt.sign_wall_clock) {
        sim = fw->opt.sign_timestamp + (uint64_t)fw->core.now_ms * 100u;
        want = sim > want ? sim : want;
    }
    if (want > s_signing.timestamp) {
        s_signing.timestamp = want;
    }
}

static void named_int(const char *name, int32_t value, uint32_t t_ms)
{
    /* the pack function copies all 10 bytes of the name field: never hand it a shorter literal
       (found by the libFuzzer harness as a global-buffer-overflow read) */
    char field[MAVLINK_MSG_NAMED_VALUE_INT_FIELD_NAME_LEN];
    mavlink_message_t m;
    size_t n = strlen(name);
    memset(field, 0, sizeof field);
    memcpy(field, name, n < sizeof field ? n : sizeof field);
    mavlink_msg_named_value_int_pack_chan(FW_SYSID, FW_COMPID, FW_CHAN, &m, t_ms, field, value);
    put(&m);
}

static int32_t sat31(uint32_t x)
{
    return (int32_t)(x > 0x7FFFFFFFu ? 0x7FFFFFFFu : x);
}

static void heartbeat_msgs(fw_t *fw)
{
    mavlink_message_t m;
    uint8_t status = fw->core.state == FW_STATE_OK ? MAV_STATE_ACTIVE
                   : fw->core.state == FW_STATE_FAILSAFE ? MAV_STATE_CRITICAL : MAV_STATE_BOOT;
    uint32_t mode = fw->core.state == FW_STATE_OK ? ROVER_MODE_GUIDED : ROVER_MODE_HOLD;
    mavlink_msg_heartbeat_pack_chan(FW_SYSID, FW_COMPID, FW_CHAN, &m, MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC,
                                    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED, mode, status);
    put(&m);
    /* voltage/current/remaining unknown; errors_comm = malformed frames */
    mavlink_msg_sys_status_pack_chan(FW_SYSID, FW_COMPID, FW_CHAN, &m, 0, 0, 0, 0, UINT16_MAX, -1, -1, 0,
                                     (uint16_t)(fw->core.malformed > 65535u ? 65535u : fw->core.malformed),
                                     0, 0, 0, 0, 0, 0, 0);
    put(&m);
}

void fw_link_heartbeat(fw_t *fw)
{
    sign_clock(fw);
    heartbeat_msgs(fw);
    flush(fw, 1);
}

void fw_link_send_reply(fw_t *fw)
{
    mavlink_message_t m;
    fw_core_t *c = &fw->core;
    float vx = (float)(c->cmd_v * FW_MAV_V_MAX);
    float yaw_rate = (float)(-(c->cmd_w * FW_MAV_OMEGA_MAX));
    sign_clock(fw);
    mavlink_msg_set_position_target_local_ned_pack_chan(FW_SYSID, FW_COMPID, FW_CHAN, &m, c->now_ms, FW_SIM_SYSID, 0,
                                                        MAV_FRAME_BODY_NED, FW_TYPE_MASK, 0.0f, 0.0f, 0.0f, vx,
                                                        0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, yaw_rate);
    put(&m);
    named_int("FW_MALF", sat31(c->malformed), c->now_ms);
    named_int("FW_GAPS", sat31(c->gaps), c->now_ms);
    named_int("FW_DUPS", sat31(c->duplicates), c->now_ms);
    named_int("FW_STALE", sat31(c->stale), c->now_ms);
    named_int("FW_RST", sat31(c->restarts), c->now_ms);
    named_int("FW_FSCNT", sat31(c->failsafe_count), c->now_ms);
    named_int("FW_MODE", (int32_t)(c->mode | ((uint32_t)c->state << 8)), c->now_ms);
    flush(fw, 1);
}

static int name_is(const char *field, const char *want)
{
    return strncmp(field, want, 10) == 0;
}

static void on_obstacle_distance(fw_core_t *c, const mavlink_message_t *m)
{
    mavlink_obstacle_distance_t od;
    unsigned k, s;
    double v[MAVLINK_MSG_OBSTACLE_DISTANCE_FIELD_DISTANCES_LEN];
    mavlink_msg_obstacle_distance_decode(m, &od);
    if (od.frame != MAV_FRAME_BODY_FRD || od.increment_f != FW_MAV_LIDAR_INCREMENT_F ||
        od.max_distance != FW_LIDAR_RANGE_CM) {
        fw_core_malformed(c);
        return;
    }
    for (k = 0; k < FW_MAV_LIDAR_CHUNKS; k++) {
        if (od.angle_offset == fw_mav_lidar_offset[k]) {
            break;
        }
    }
    if (k == FW_MAV_LIDAR_CHUNKS) {
        fw_core_malformed(c);
        return;
    }
    for (s = 0; s < fw_mav_lidar_count[k]; s++) {
        uint16_t d = od.distances[fw_mav_lidar_count[k] - 1u - s];
        v[s] = fw_lidar_input(d > FW_LIDAR_RANGE_CM ? 1.0 : (double)d / (double)FW_LIDAR_RANGE_CM);
    }
    fw_core_part(c, k, (uint32_t)(od.time_usec / 1000u), fw_mav_lidar_first[k], v, fw_mav_lidar_count[k]);
}

static void on_message(fw_t *fw, const mavlink_message_t *m)
{
    fw_core_t *c = &fw->core;
    switch (m->msgid) {
    case MAVLINK_MSG_ID_OBSTACLE_DISTANCE:
        on_obstacle_distance(c, m);
        break;
    case MAVLINK_MSG_ID_ATTITUDE: {
        double v[2];
        double yaw = (double)mavlink_msg_attitude_get_yaw(m);
        v[0] = sin(yaw);
        v[1] = cos(yaw);
#ifdef FW_TILT_INDEX
        {
            /* the same message fills the tilt inputs, apart from the heading's: one part, two ranges */
            double t[2];
            t[0] = fw_clip_unit((double)mavlink_msg_attitude_get_pitch(m) / FW_TILT_FULL_SCALE_RAD);
            t[1] = fw_clip_unit((double)mavlink_msg_attitude_get_roll(m) / FW_TILT_FULL_SCALE_RAD);
            fw_core_part2(c, FW_MAV_PART_ATTITUDE, mavlink_msg_attitude_get_time_boot_ms(m), FW_COMPASS_INDEX, v, 2u,
                          FW_TILT_INDEX, t, 2u);
        }
#else
        fw_core_part(c, FW_MAV_PART_ATTITUDE, mavlink_msg_attitude_get_time_boot_ms(m), FW_COMPASS_INDEX, v, 2u);
#endif
        break;
    }
    case MAVLINK_MSG_ID_NAMED_VALUE_INT: {
        mavlink_named_value_int_t nv;
        mavlink_msg_named_value_int_decode(m, &nv);
        if (name_is(nv.name, "SIM_SYNC")) {
            fw_on_sync(fw);
            if (fw_core_sync(c, (uint32_t)nv.value, nv.time_boot_ms, nv.time_boot_ms)) {
                fw_link_send_reply(fw);
            }
        }
#ifdef FW_MAV_PART_BEACONS
        else if (name_is(nv.name, "BEACONS")) {
            double v[2 * FW_NUM_TARGETS];
            unsigned t;
            uint32_t bits = (uint32_t)nv.value;
            for (t = 0; t < FW_NUM_TARGETS; t++) {
                v[2 * t] = (double)((bits >> t) & 1u);
                v[2 * t + 1] = (double)((bits >> (16u + t)) & 1u);
            }
            fw_core_part(c, FW_MAV_PART_BEACONS, nv.time_boot_ms, FW_GOAL_INDEX, v, 2u * FW_NUM_TARGETS);
        }
#endif
        break;
    }
    case MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: {
        mavlink_named_value_float_t nv;
        double v[1];
        mavlink_msg_named_value_float_decode(m, &nv);
        v[0] = (double)nv.value;
        if (name_is(nv.name, "HAZARD")) {
            fw_core_part(c, FW_MAV_PART_HAZARD, nv.time_boot_ms, FW_HAZARD_INDEX, v, 1u);
        }
#ifdef FW_MAV_PART_GOAL_DX
        else if (name_is(nv.name, "GOAL_DX")) {
            fw_core_part(c, FW_MAV_PART_GOAL_DX, nv.time_boot_ms, FW_GOAL_INDEX, v, 1u);
        } else if (name_is(nv.name, "GOAL_DY")) {
            fw_core_part(c, FW_MAV_PART_GOAL_DY, nv.time_boot_ms, FW_GOAL_INDEX + 1u, v, 1u);
        }
#endif
#ifdef FW_MAV_PART_HOME_DX
        else if (name_is(nv.name, "HOME_DX")) {
            fw_core_part(c, FW_MAV_PART_HOME_DX, nv.time_boot_ms, FW_HOME_INDEX, v, 1u);
        } else if (name_is(nv.name, "HOME_DY")) {
            fw_core_part(c, FW_MAV_PART_HOME_DY, nv.time_boot_ms, FW_HOME_INDEX + 1u, v, 1u);
        }
#endif
#ifdef FW_MAV_PART_MSN_CLOCK
        else if (name_is(nv.name, "MSN_CLOCK")) {
            fw_core_part(c, FW_MAV_PART_MSN_CLOCK, nv.time_boot_ms, FW_CLOCK_INDEX, v, 1u);
        }
#endif
#ifdef FW_MAV_PART_TGT_LEFT
        else if (name_is(nv.name, "TGT_LEFT")) {
            fw_core_part(c, FW_MAV_PART_TGT_LEFT, nv.time_boot_ms, FW_LEFT_INDEX, v, 1u);
        }
#endif
        break;
    }
    default:
        break; /* HEARTBEAT and anything else: nothing to do */
    }
}

void fw_link_rx(fw_t *fw, const uint8_t *buf, size_t len)
{
    mavlink_status_t *st = mavlink_get_channel_status(FW_CHAN);
    mavlink_message_t msg;
    mavlink_status_t rs;
    size_t i;
    uint8_t errors_before = st->parse_error;
    for (i = 0; i < len; i++) {
        uint8_t r = mavlink_frame_char(FW_CHAN, buf[i], &msg, &rs);
        if (r == MAVLINK_FRAMING_OK) {
            on_message(fw, &msg);
        } else if (r == MAVLINK_FRAMING_BAD_CRC || r == MAVLINK_FRAMING_BAD_SIGNATURE) {
            fw_core_malformed(&fw->core);
        }
    }
    if (st->parse_error != errors_before) {
        fw_core_malformed(&fw->core);
    }
    if (st->parse_state != MAVLINK_PARSE_STATE_IDLE && st->parse_state != MAVLINK_PARSE_STATE_UNINIT) {
        /* a datagram holds whole messages: a partial one at its end was truncated */
        fw_core_malformed(&fw->core);
        st->parse_state = MAVLINK_PARSE_STATE_IDLE;
    }
}

/*
 * main_posix.c - SITL entry point: parse options, open the POSIX HAL, run the board's main loop.
 *
 *   rover_fw [--socketcan CHANNEL] [--local-port P] [--remote-port P] [--gcs-port P]
 *            [--deadline-ms MS] [--wall-deadline-ms MS] [--heartbeat-ms MS] [--sign]
 *            [--sign-timestamp T] [--sign-clock {sim,wall}]
 *
 * Numbers are checked: a value that is no number, or out of range (--deadline-ms 10..10000,
 * ports 1..65535), is a usage error (exit 2), never a silent wrap (a deadline of -1 must not
 * become 4294967295 ms, which would switch the watchdog off).
 * --sign-timestamp: the MAVLink signing clock at start, 10 us units since 2015-01-01 UTC
 * (default: this machine's clock); --sign-clock: what advances it (default wall).
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fw.h"
#include "hal_posix.h"

static fw_t s_fw;

/* The signing epoch, 2015-01-01 00:00:00 UTC, in Unix seconds. */
#define FW_SIGN_EPOCH_UNIX 1420070400.0

static unsigned long long arg_range(int argc, char **argv, int *i, unsigned long long lo,
                                    unsigned long long hi)
{
    const char *name = argv[*i];
    const char *text;
    char *end = NULL;
    unsigned long long v;
    if (*i + 1 >= argc) {
        fprintf(stderr, "%s needs a value\n", name);
        exit(2);
    }
    *i += 1;
    text = argv[*i];
    errno = 0;
    v = strtoull(text, &end, 10);
    /* strtoull accepts "-1" (and wraps it): only plain digits are a number here */
    if (text[0] < '0' || text[0] > '9' || errno != 0 || end == NULL || *end != '\0' || v < lo || v > hi) {
        fprintf(stderr, "%s must be a whole number in [%llu, %llu], got %s\n", name, lo, hi, text);
        exit(2);
    }
    return v;
}

static uint64_t sign_now(void)
{
    double s = difftime(time(NULL), (time_t)0) - FW_SIGN_EPOCH_UNIX;
    return s > 0 ? (uint64_t)(s * 100000.0) : 1u;
}

int main(int argc, char **argv)
{
    hal_posix_config_t hal;
    fw_options_t opt;
    int i;
    memset(&hal, 0, sizeof hal);
    memset(&opt, 0, sizeof opt);
    opt.deadline_ms = 200;
    opt.heartbeat_ms = 1000;
    opt.sign_wall_clock = 1;
    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--socketcan") == 0 && i + 1 < argc) {
            hal.socketcan = 1;
            hal.channel = argv[++i];
        } else if (strcmp(argv[i], "--local-port") == 0) {
            hal.local_port = (uint16_t)arg_range(argc, argv, &i, 0, 65535); /* 0: any free port */
        } else if (strcmp(argv[i], "--remote-port") == 0) {
            hal.remote_port = (uint16_t)arg_range(argc, argv, &i, 1, 65535);
        } else if (strcmp(argv[i], "--gcs-port") == 0) {
            hal.gcs_port = (uint16_t)arg_range(argc, argv, &i, 1, 65535);
        } else if (strcmp(argv[i], "--deadline-ms") == 0) {
            opt.deadline_ms = (uint32_t)arg_range(argc, argv, &i, 10, 10000);
        } else if (strcmp(argv[i], "--wall-deadline-ms") == 0) {
            opt.wall_deadline_ms = (uint32_t)arg_range(argc, argv, &i, 0, 10000); /* 0: off */
        } else if (strcmp(argv[i], "--heartbeat-ms") == 0) {
            opt.heartbeat_ms = (uint32_t)arg_range(argc, argv, &i, 10, 60000);
        } else if (strcmp(argv[i], "--sign") == 0) {
            opt.sign = 1;
        } else if (strcmp(argv[i], "--sign-timestamp") == 0) {
            opt.sign_timestamp = (uint64_t)arg_range(argc, argv, &i, 1, 0xFFFFFFFFFFFFull); /* 48 bits */
        } else if (strcmp(argv[i], "--sign-clock") == 0 && i + 1 < argc) {
            i++;
            if (strcmp(argv[i], "sim") == 0 || strcmp(argv[i], "wall") == 0) {
                opt.sign_wall_clock = strcmp(argv[i], "wall") == 0;
            } else {
                fprintf(stderr, "--sign-clock must be sim or wall, got %s\n", argv[i]);
                return 2;
            }
        } else {
            fprintf(stderr, "unknown option %s\n", argv[i]);
            return 2;
        }
    }
    if (opt.sign && opt.sign_timestamp == 0) {
        opt.sign_timestamp = sign_now();
    }
    if (hal_posix_open(&hal) != 0) {
        return 1;
    }
    fw_init(&s_fw, &opt);
    return fw_main_loop(&s_fw);
}

/*
 * main_posix.c - SITL entry point: parse options, open the POSIX HAL, run the board's main loop.
 *
 *   rover_fw [--socketcan CHANNEL] [--local-port P] [--remote-port P] [--gcs-port P]
 *            [--deadline-ms MS] [--wall-deadline-ms MS] [--heartbeat-ms MS] [--sign]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fw.h"
#include "hal_posix.h"

static fw_t s_fw;

static unsigned long arg_num(int argc, char **argv, int *i)
{
    if (*i + 1 >= argc) {
        fprintf(stderr, "%s needs a value\n", argv[*i]);
        exit(2);
    }
    *i += 1;
    return strtoul(argv[*i], NULL, 10);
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
    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--socketcan") == 0 && i + 1 < argc) {
            hal.socketcan = 1;
            hal.channel = argv[++i];
        } else if (strcmp(argv[i], "--local-port") == 0) {
            hal.local_port = (uint16_t)arg_num(argc, argv, &i);
        } else if (strcmp(argv[i], "--remote-port") == 0) {
            hal.remote_port = (uint16_t)arg_num(argc, argv, &i);
        } else if (strcmp(argv[i], "--gcs-port") == 0) {
            hal.gcs_port = (uint16_t)arg_num(argc, argv, &i);
        } else if (strcmp(argv[i], "--deadline-ms") == 0) {
            opt.deadline_ms = (uint32_t)arg_num(argc, argv, &i);
        } else if (strcmp(argv[i], "--wall-deadline-ms") == 0) {
            opt.wall_deadline_ms = (uint32_t)arg_num(argc, argv, &i);
        } else if (strcmp(argv[i], "--heartbeat-ms") == 0) {
            opt.heartbeat_ms = (uint32_t)arg_num(argc, argv, &i);
        } else if (strcmp(argv[i], "--sign") == 0) {
            opt.sign = 1;
        } else {
            fprintf(stderr, "unknown option %s\n", argv[i]);
            return 2;
        }
    }
    if (hal_posix_open(&hal) != 0) {
        return 1;
    }
    fw_init(&s_fw, &opt);
    return fw_main_loop(&s_fw);
}

/*
 * fuzz_link.c - libFuzzer target for the firmware's frame decoding (CAN or MAVLink, whichever
 * link it is linked with). The input is a sequence of records, each one length byte and that many
 * bytes, every record handed to fw_link_rx as one datagram, exactly as the HAL would.
 * Beyond "no crash, no sanitizer report", it checks the core's invariants after every datagram.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include "fw.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void check(const fw_t *fw)
{
    const fw_core_t *c = &fw->core;
    if (c->have_count > FW_NUM_PARTS || !(c->cmd_v >= -1.0 && c->cmd_v <= 1.0) ||
        !(c->cmd_w >= -1.0 && c->cmd_w <= 1.0) || c->mode > FW_MODE_BOOT || c->state > FW_STATE_FAILSAFE) {
        abort();
    }
    if ((c->mode == FW_MODE_FAILSAFE || c->mode == FW_MODE_BOOT) && (c->cmd_v != 0.0 || c->cmd_w != 0.0)) {
        abort(); /* failsafe and boot must command zero velocity */
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static fw_t fw;
    static uint8_t buf[256];
    fw_options_t opt;
    size_t i = 0;
    memset(&opt, 0, sizeof opt);
    opt.deadline_ms = 200;
    fw_init(&fw, &opt);
    while (i < size) {
        size_t n = data[i++];
        if (n > size - i) {
            n = size - i;
        }
        memcpy(buf, data + i, n); /* a private copy: the decoder may not read past n */
        fw_link_rx(&fw, buf, n);
        check(&fw);
        i += n;
    }
    return 0;
}

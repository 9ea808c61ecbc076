/*
 * fw_crc8.h - CRC-8 SAE J1850 (poly 0x1D, init/xorout 0xFF) over the 11-bit id and the payload.
 * A virtual bus has no CAN-controller CRC, and even a real one does not protect against a frame
 * routed under the wrong id; this end-to-end check does both. Mirrors hil/can_db.py:crc8.
 */
#ifndef FW_CRC8_H
#define FW_CRC8_H

#include <stddef.h>
#include <stdint.h>

static inline uint8_t fw_crc8_byte(uint8_t crc, uint8_t b)
{
    int k;
    crc ^= b;
    for (k = 0; k < 8; k++) {
        crc = (uint8_t)((crc & 0x80u) ? (((unsigned)crc << 1) ^ 0x1Du) : ((unsigned)crc << 1));
    }
    return crc;
}

static inline uint8_t fw_crc8(uint32_t can_id, const uint8_t *data, size_t n)
{
    uint8_t crc = 0xFFu;
    size_t i;
    crc = fw_crc8_byte(crc, (uint8_t)(can_id & 0xFFu));
    crc = fw_crc8_byte(crc, (uint8_t)((can_id >> 8) & 0x07u));
    for (i = 0; i < n; i++) {
        crc = fw_crc8_byte(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

#endif

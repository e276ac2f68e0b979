/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0.
 * Check value: crc16_ccitt_false("123456789", 9) == 0x29B1. */
#ifndef CIRCUMSENSE_CRC16_H
#define CIRCUMSENSE_CRC16_H

#include <stdint.h>

static inline uint16_t crc16_ccitt_false(const uint8_t *data, uint8_t len)
{
    uint16_t crc = 0xFFFFU;
    while (len--) {
        uint8_t b;
        crc ^= (uint16_t)((uint16_t)(*data++) << 8);
        for (b = 0U; b < 8U; b++) {
            crc = (crc & 0x8000U) ? (uint16_t)((crc << 1) ^ 0x1021U) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

#endif

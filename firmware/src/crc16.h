/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0.
 * Check value: crc16_ccitt_false("123456789", 9) == 0x29B1.
 *
 * avr-libc's _crc_xmodem_update is this CRC's update (poly 0x1021, MSB first; CRC-XMODEM is the
 * same started from 0) for one byte, in hand-written assembly: 31 cycles (1.9 us) a byte in this
 * loop, where the bit-by-bit loop (the portable C in ../PROTOCOL.md) takes 107 (6.7 us).
 * tests/firmware/test_crc.py runs both on the simulated ATmega328P and checks the value above. */
#ifndef CIRCUMSENSE_CRC16_H
#define CIRCUMSENSE_CRC16_H

#include <stdint.h>
#include <util/crc16.h>

static inline uint16_t crc16_ccitt_false(const uint8_t *data, uint8_t len)
{
    uint16_t crc = 0xFFFFU;
    while (len--) {
        crc = _crc_xmodem_update(crc, *data++);
    }
    return crc;
}

#endif

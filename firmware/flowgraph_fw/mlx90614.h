// The end effector's infrared thermometer, a Melexis MLX90614 on the TWI (I2C/SMBus) bus, read without
// blocking the main loop (see mlx90614.cpp).
#pragma once
#include <stdint.h>

#define MLX_ADDR 0x5A              // the factory default 7-bit SMBus address (EEPROM 0x0E)
#define MLX_RAM_TA 0x06            // RAM: linearised ambient temperature
#define MLX_RAM_TOBJ1 0x07         // RAM: linearised object temperature (zone 1)
#define MLX_SCL_HZ 100000UL        // SMBus clock: the part takes 10..100 kHz
#define MLX_TIMEOUT_US 3000UL      // a read takes ~0.55 ms of bus time at 100 kHz: no end by then, the bus hangs

// What mlx_poll() says.
enum {
    MLX_IDLE = 0,      // no read under way, none finished since the last poll
    MLX_BUSY,          // a read is under way
    MLX_OK,            // a read finished: PEC right, error flag clear, *raw is the word
    MLX_NACK,          // the part did not acknowledge its address or a byte (absent, asleep, wrong address)
    MLX_BUS_ERROR,     // bus error, lost arbitration or an unexpected TWI state
    MLX_TIMEOUT,       // the read did not end within MLX_TIMEOUT_US (a held bus): the TWI was reset
    MLX_PEC,           // the PEC (CRC-8 of the whole transaction) did not match
    MLX_ERROR_FLAG,    // the word came with bit 15 set: the part flags its reading as invalid
};

// Set the TWI up as a 100 kHz SMBus master (SDA A4, SCL A5; the bus needs external pull-ups).
void mlx_init();
// Start an SMBus "read word" of `command` (a RAM address 0x00..0x1F, an EEPROM address 0x20..0x3F);
// false (nothing started) while a read is under way.
bool mlx_start(uint8_t command);
// Call from the main loop: the state of the read (above); a finished read's result is returned once.
uint8_t mlx_poll(uint16_t *raw);
// The part's PEC: CRC-8, polynomial x^8 + x^2 + x + 1 (0x07), initial 0, MSB first, over every byte of the
// transaction but the PEC: address+W, command, address+R, data LSB, data MSB.
uint8_t mlx_pec(const uint8_t *bytes, uint8_t n);
// A temperature word (0.02 K per unit) in centi-degC: raw * 2 - 27315, exactly.
static inline int32_t mlx_centi_celsius(uint16_t raw) { return 2L * (int32_t)(raw & 0x7FFF) - 27315L; }

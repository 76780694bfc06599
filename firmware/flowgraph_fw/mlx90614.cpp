// MLX90614 SMBus "read word", interrupt-driven on the ATmega328P's TWI, never waiting in the main loop.
//
// The transaction (MLX90614 data sheet, "Read Word"; SMBus 2.0):
//     S  addr+W A  command A  Sr  addr+R A  LSB A  MSB A  PEC N  P
// The PEC is the CRC-8 (0x07) of addr+W, command, addr+R, LSB and MSB. A temperature word is in 0.02 K;
// bit 15 of a linearised temperature is the part's error flag.
//
// Why not the Arduino Wire library: its calls wait in a loop until the transfer ends (~0.55 ms at 100 kHz,
// up to the timeout when the bus hangs), and its ISR waits for the STOP to be sent with interrupts off
// (twi_stop(): up to the whole timeout on a held bus), which would hold back the step interrupt. Here the
// TWI interrupt moves the transaction on (one short ISR per bus event, six per read), the main loop only
// starts a read and looks at the result, and a read that has not ended after MLX_TIMEOUT_US is abandoned
// by resetting the TWI (TWEN off and on releases SDA and SCL), checked from the main loop.
//
// The status after addr+W is taken as an ACK when it is either TW_MT_SLA_ACK (0x18, the data sheet's) or
// TW_MT_DATA_ACK (0x28, what simavr 1.6 reports there), and a NACK as 0x20 or 0x30; every other step
// checks its one expected status. The phase variable, not the status alone, says what was sent last.

#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/twi.h>

#include "mlx90614.h"

enum { S_IDLE, S_BUSY, S_DONE, S_FAILED };
enum { P_START, P_SLA_W, P_COMMAND, P_RESTART, P_SLA_R, P_DATA };

#define TWCR_GO (_BV(TWINT) | _BV(TWEN) | _BV(TWIE))           // clear TWINT: do the next bus step
#define TWCR_STOP (_BV(TWINT) | _BV(TWEN) | _BV(TWSTO))        // send STOP; no interrupt follows

static volatile uint8_t state = S_IDLE;
static volatile uint8_t phase;
static volatile uint8_t fail_status;      // TWSR when the read failed
static volatile uint8_t data[3];          // LSB, MSB, PEC
static volatile uint8_t n_data;
static uint8_t command;
static uint32_t started_us;

uint8_t mlx_pec(const uint8_t *bytes, uint8_t n) {
    uint8_t c = 0;
    while (n--) {
        c ^= *bytes++;
        for (uint8_t b = 0; b < 8; b++) c = (c & 0x80) ? (uint8_t)((c << 1) ^ 0x07) : (uint8_t)(c << 1);
    }
    return c;
}

void mlx_init() {
    // SDA (PC4) and SCL (PC5) as inputs without the internal pull-ups: the bus has its own (4.7 kOhm to
    // the part's supply), which a 3 V part must not see pulled to 5 V.
    TWSR = 0;                                          // prescaler 1
    TWBR = (uint8_t)((F_CPU / MLX_SCL_HZ - 16) / 2);   // SCL = F_CPU / (16 + 2 TWBR): 72 for 100 kHz at 16 MHz
    TWCR = _BV(TWEN);
    state = S_IDLE;
}

// Abandon whatever the TWI is doing: with TWEN off it lets go of SDA and SCL and forgets the transfer.
static void reset_twi() {
    TWCR = 0;
    TWCR = _BV(TWEN);
}

static void fail(uint8_t status) {
    fail_status = status;
    // after a lost arbitration the bus belongs to another master: just let go; else end with a STOP
    // (which is also how a bus error, status 0x00, is cleared)
    TWCR = status == TW_MT_ARB_LOST ? (uint8_t)(_BV(TWINT) | _BV(TWEN)) : (uint8_t)TWCR_STOP;
    state = S_FAILED;
}

ISR(TWI_vect) {
    uint8_t st = TW_STATUS;
    if (state != S_BUSY) {  // a late event of an abandoned read: ignore it, interrupt off
        TWCR = _BV(TWEN);
        return;
    }
    switch (phase) {
    case P_START:
        if (st != TW_START) return fail(st);
        TWDR = (uint8_t)(MLX_ADDR << 1 | TW_WRITE);
        TWCR = TWCR_GO;
        phase = P_SLA_W;
        break;
    case P_SLA_W:
        if (st != TW_MT_SLA_ACK && st != TW_MT_DATA_ACK) return fail(st);
        TWDR = command;
        TWCR = TWCR_GO;
        phase = P_COMMAND;
        break;
    case P_COMMAND:
        if (st != TW_MT_DATA_ACK) return fail(st);
        TWCR = TWCR_GO | _BV(TWSTA);  // repeated START
        phase = P_RESTART;
        break;
    case P_RESTART:
        if (st != TW_REP_START) return fail(st);
        TWDR = (uint8_t)(MLX_ADDR << 1 | TW_READ);
        TWCR = TWCR_GO;  // TWSTA cleared
        phase = P_SLA_R;
        break;
    case P_SLA_R:
        if (st != TW_MR_SLA_ACK) return fail(st);
        n_data = 0;
        TWCR = TWCR_GO | _BV(TWEA);  // receive the LSB, ACK it
        phase = P_DATA;
        break;
    case P_DATA: {
        uint8_t n = n_data;
        if (st != (n < 2 ? TW_MR_DATA_ACK : TW_MR_DATA_NACK)) return fail(st);
        data[n++] = TWDR;
        n_data = n;
        if (n == 3) {  // the PEC, NACKed: done
            TWCR = TWCR_STOP;
            state = S_DONE;
        } else {
            TWCR = n < 2 ? (uint8_t)(TWCR_GO | _BV(TWEA)) : (uint8_t)TWCR_GO;  // ACK the MSB, NACK the PEC
        }
        break;
    }
    }
}

bool mlx_start(uint8_t cmd) {
    if (state == S_BUSY) return false;
    // the previous read's STOP is still not on the bus (SCL or SDA held): start afresh
    if (TWCR & _BV(TWSTO)) reset_twi();
    command = cmd;
    phase = P_START;
    n_data = 0;
    started_us = micros();
    state = S_BUSY;
    TWCR = TWCR_GO | _BV(TWSTA);
    return true;
}

uint8_t mlx_poll(uint16_t *raw) {
    uint8_t s = state;
    if (s == S_IDLE) return MLX_IDLE;
    if (s == S_BUSY) {
        if (micros() - started_us < MLX_TIMEOUT_US) return MLX_BUSY;
        uint8_t sreg = SREG;
        cli();
        s = state;  // it may have ended meanwhile
        if (s == S_BUSY) {
            reset_twi();
            state = S_IDLE;
        }
        SREG = sreg;
        if (s == S_BUSY) return MLX_TIMEOUT;
    }
    state = S_IDLE;
    if (s == S_FAILED) {
        uint8_t st = fail_status;
        return (st == TW_MT_SLA_NACK || st == TW_MT_DATA_NACK || st == TW_MR_SLA_NACK) ? MLX_NACK : MLX_BUS_ERROR;
    }
    const uint8_t frame[5] = {(uint8_t)(MLX_ADDR << 1 | TW_WRITE), command, (uint8_t)(MLX_ADDR << 1 | TW_READ),
                              data[0], data[1]};
    if (mlx_pec(frame, 5) != data[2]) return MLX_PEC;
    uint16_t word = (uint16_t)data[1] << 8 | data[0];
    if (word & 0x8000) return MLX_ERROR_FLAG;
    *raw = word;
    return MLX_OK;
}

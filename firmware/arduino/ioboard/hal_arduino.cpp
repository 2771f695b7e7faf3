// The I/O board's hardware layer on an Arduino Mega 2560 (ATmega2560, 16 MHz): iob_hal.h.
//
// Serial: USB (Serial, UART0 through the 16U2) at 1 Mbaud, 8N1.
// Encoders (pin-change on both channels, 4× decoding in iob_quad_update): 0 = pins 2/3 (INT4/INT5),
//   1 = pins 18/19 (INT3/INT2), 2 = pins 20/21 (INT1/INT0; the I2C pins, so no I2C on this board).
// PWM (16-bit timers, fast PWM mode 14, TOP = ICRn, prescaler 8 → 0.5-µs ticks; OCRnx is double-buffered,
//   so a new pulse width starts with the next frame and a pulse under way is finished):
//   Timer4 400 Hz → outputs 0, 1, 2 on pins 6, 7, 8; Timer5 400 Hz → outputs 3, 4, 5 on pins 46, 45, 44;
//   Timer1 50 Hz → outputs 6, 7 on pins 11, 12. An output that is off has its compare output
//   disconnected and its pin driven low: no pulses at all (in mode 14 OCR = 0 would still give a glitch).
// Analog: outputs 0 and 1 through an MCP4922 (SPI, CS on pin 53, LDAC tied low) and the ±6 V level
//   shifter (iob_dac.h); AMP_EN (pin 9) enables the amplifiers only once both DAC channels sit at 0 V.
// E-stop: pin 4, normally-closed contact to GND with the internal pull-up: open (pressed, or a cut wire) reads high.
// micros() has a 4-µs resolution on a 16-MHz AVR: so do SAMPLE's t_us.

#include <Arduino.h>
#include <SPI.h>

#include "hal_arduino.h"
#include "iob_board.h"
#include "iob_dac.h"
#include "iob_quad.h"

namespace {

const uint8_t PIN_DAC_CS = 53;
const uint8_t PIN_AMP_EN = 9;
const uint8_t PIN_ESTOP = 4;
const uint16_t TOP_400HZ = 4999;   // 2 MHz / 400 Hz − 1
const uint16_t TOP_50HZ = 39999;   // 2 MHz / 50 Hz − 1
const SPISettings DAC_SPI(8000000, MSBFIRST, SPI_MODE0);

volatile iob_quad_t encoders[IOB_BOARD_ENCODERS];

// One PWM output: its pin, its timer's control register A, its compare register and COM1 bit.
struct PwmOutput {
  uint8_t pin;
  volatile uint8_t *tccra;
  volatile uint16_t *ocr;
  uint8_t com_bit;
};

const PwmOutput PWM[IOB_BOARD_OUTPUTS] = {
    {6, &TCCR4A, &OCR4A, COM4A1}, {7, &TCCR4A, &OCR4B, COM4B1}, {8, &TCCR4A, &OCR4C, COM4C1},
    {46, &TCCR5A, &OCR5A, COM5A1}, {45, &TCCR5A, &OCR5B, COM5B1}, {44, &TCCR5A, &OCR5C, COM5C1},
    {11, &TCCR1A, &OCR1A, COM1A1}, {12, &TCCR1A, &OCR1B, COM1B1},
};

// Direct port reads in the ISRs (digitalRead takes ~4 µs): pin 2 = PE4, 3 = PE5, 18 = PD3, 19 = PD2, 20 = PD1, 21 = PD0.
void encoder0() { uint8_t e = PINE; iob_quad_update(&encoders[0], (e >> PE4) & 1u, (e >> PE5) & 1u); }
void encoder1() { uint8_t d = PIND; iob_quad_update(&encoders[1], (d >> PD3) & 1u, (d >> PD2) & 1u); }
void encoder2() { uint8_t d = PIND; iob_quad_update(&encoders[2], (d >> PD1) & 1u, (d >> PD0) & 1u); }

// Fast PWM mode 14 (WGM = 1110, TOP = ICR), prescaler 8, every compare output disconnected.
void start_timer(volatile uint8_t *tccra, volatile uint8_t *tccrb, volatile uint16_t *icr, uint16_t top, uint8_t wgm1,
                 uint8_t wgm3, uint8_t wgm2, uint8_t cs1) {
  *tccra = _BV(wgm1);
  *tccrb = _BV(wgm3) | _BV(wgm2) | _BV(cs1);
  *icr = top;
}

void dac_write(uint8_t channel, uint16_t code) {
  SPI.beginTransaction(DAC_SPI);
  digitalWrite(PIN_DAC_CS, LOW);
  SPI.transfer16(iob_dac_word(channel, code));
  digitalWrite(PIN_DAC_CS, HIGH);
  SPI.endTransaction();
}

}  // namespace

void hal_arduino_begin() {
  pinMode(PIN_AMP_EN, OUTPUT);
  digitalWrite(PIN_AMP_EN, LOW);  // amplifiers disabled (and pulled down in hardware) until the DAC sits at 0 V
  pinMode(PIN_ESTOP, INPUT_PULLUP);
  pinMode(PIN_DAC_CS, OUTPUT);
  digitalWrite(PIN_DAC_CS, HIGH);
  SPI.begin();
  dac_write(0, IOB_DAC_ZERO);
  dac_write(1, IOB_DAC_ZERO);
  digitalWrite(PIN_AMP_EN, HIGH);

  for (uint8_t i = 0; i < IOB_BOARD_OUTPUTS; i++) {
    pinMode(PWM[i].pin, OUTPUT);
    digitalWrite(PWM[i].pin, LOW);
  }
  start_timer(&TCCR4A, &TCCR4B, &ICR4, TOP_400HZ, WGM41, WGM43, WGM42, CS41);
  start_timer(&TCCR5A, &TCCR5B, &ICR5, TOP_400HZ, WGM51, WGM53, WGM52, CS51);
  start_timer(&TCCR1A, &TCCR1B, &ICR1, TOP_50HZ, WGM11, WGM13, WGM12, CS11);

  static const uint8_t pins[IOB_BOARD_ENCODERS][2] = {{2, 3}, {18, 19}, {20, 21}};
  static void (*const isr[IOB_BOARD_ENCODERS])() = {encoder0, encoder1, encoder2};
  for (uint8_t i = 0; i < IOB_BOARD_ENCODERS; i++) {
    pinMode(pins[i][0], INPUT_PULLUP);  // open-collector encoders; push-pull ones do not mind
    pinMode(pins[i][1], INPUT_PULLUP);
    iob_quad_init(&encoders[i], digitalRead(pins[i][0]), digitalRead(pins[i][1]));
    attachInterrupt(digitalPinToInterrupt(pins[i][0]), isr[i], CHANGE);
    attachInterrupt(digitalPinToInterrupt(pins[i][1]), isr[i], CHANGE);
  }
  Serial.begin(1000000);
}

extern "C" {

uint32_t hal_micros(void) { return micros(); }

size_t hal_serial_read(uint8_t *buf, size_t cap) {
  size_t n = 0;
  while (n < cap && Serial.available() > 0) buf[n++] = (uint8_t)Serial.read();
  return n;
}

void hal_serial_write(const uint8_t *buf, size_t n) { Serial.write(buf, n); }

void hal_encoders_latch(int32_t *counts, uint32_t *t_us) {
  noInterrupts();  // all counters and the clock at one instant (a 32-bit read is 4 instructions on an 8-bit CPU)
  for (uint8_t i = 0; i < IOB_BOARD_ENCODERS; i++) counts[i] = iob_quad_count(&encoders[i]);
  *t_us = micros();
  interrupts();
}

void hal_output(uint8_t index, uint8_t drive, int16_t value) {
  const PwmOutput &out = PWM[index];
  if (drive == IOB_DRIVE_PWM) {
    *out.ocr = (uint16_t)value * 2u;  // 0.5-µs ticks; iob_board only passes 500–2500 µs
    *out.tccra |= _BV(out.com_bit);   // non-inverting: high from BOTTOM to the compare match
  } else {
    *out.tccra &= (uint8_t)~_BV(out.com_bit);
    digitalWrite(out.pin, LOW);
  }
  if (index < 2) dac_write(index, drive == IOB_DRIVE_ANALOG ? iob_dac_code(value) : IOB_DAC_ZERO);
}

uint8_t hal_estop_pressed(void) { return digitalRead(PIN_ESTOP) == HIGH; }

}  // extern "C"

// Lab I/O board firmware (protocol v2, drivers/ioboard/PROTOCOL.md) for the Arduino Mega 2560.
//
// The protocol, watchdog, quadrature decoder and board behaviour are the portable core in firmware/src
// (an Arduino library: arduino-cli compile --fqbn arduino:avr:mega --library firmware/src
// firmware/arduino/ioboard); this sketch only runs its main loop on the Mega's hardware layer
// (hal_arduino.cpp). Wiring and bring-up: firmware/README.md.

#include "hal_arduino.h"
#include "iob_board.h"

static iob_board_t board;

void setup() {
  hal_arduino_begin();   // serial at 1 Mbaud, encoder interrupts, timers, DAC at 0 V, amplifiers enabled last
  iob_board_init(&board);  // power-up state: every output unconfigured (no pulses, 0 V), watchdog 100 ms
}

void loop() {
  iob_board_poll(&board);  // watchdog, then every frame received so far; must run every < 0.6 ms (64-byte RX FIFO at 1 Mbaud)
}

// The ATmega2560 hardware layer of the I/O board (iob_hal.h): pins and timers in hal_arduino.cpp, firmware/README.md.
#ifndef IOB_HAL_ARDUINO_H
#define IOB_HAL_ARDUINO_H

#include "iob_hal.h"

// Set up serial, encoder interrupts, the PWM timers and the DAC; every output off.
void hal_arduino_begin();

#endif

/* The analog output chain's arithmetic: amplifier input [mV] → MCP4922 code and SPI word.
 *
 * Chain (firmware/README.md, "Analog outputs"): MCP4922 12-bit DAC, VREF = 2.500 V (LM4040-2.5), gain 2×,
 * so V_dac = 5.000 V · code / 4096; then a difference amplifier, V_amp = 2.4 · (V_dac − 2.500 V), gives
 * the amplifiers' ±6 V. One code is 12 V / 4096 = 2.93 mV; code 2048 is 0 V; +6 V needs code 4096, one
 * past the DAC's top, so +6000 mV gives 4095 = +5.997 V. Portable, so it is tested on the host.
 */
#ifndef IOB_DAC_H
#define IOB_DAC_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define IOB_DAC_SPAN_MV 12000 /* amplifier volts over the DAC's 4096 codes [mV] */
#define IOB_DAC_ZERO 2048u    /* the code for 0 V at the amplifier */

/* The DAC code nearest to ``mv`` [mV] at the amplifier input, within the DAC's 0 … 4095. */
uint16_t iob_dac_code(int16_t mv);

/* The 16-bit SPI word writing ``code`` to DAC channel ``channel`` (0 = A, 1 = B): unbuffered VREF, gain 2×, active. */
uint16_t iob_dac_word(uint8_t channel, uint16_t code);

#ifdef __cplusplus
}
#endif

#endif

/* The analog output chain's arithmetic (iob_dac.h). */
#include "iob_dac.h"

#define MCP4922_CHANNEL_B 0x8000u
#define MCP4922_ACTIVE 0x1000u /* SHDN bit: output on; GA = 0 (2×), BUF = 0 */

uint16_t iob_dac_code(int16_t mv)
{
    int32_t num = (int32_t)mv * 4096l;                      /* codes · (span/1 mV) */
    int32_t steps = (num >= 0 ? num + IOB_DAC_SPAN_MV / 2 : num - IOB_DAC_SPAN_MV / 2) / IOB_DAC_SPAN_MV; /* nearest */
    int32_t code = (int32_t)IOB_DAC_ZERO + steps;
    return (uint16_t)(code < 0 ? 0 : code > 4095 ? 4095 : code);
}

uint16_t iob_dac_word(uint8_t channel, uint16_t code)
{
    return (uint16_t)((channel ? MCP4922_CHANNEL_B : 0u) | MCP4922_ACTIVE | (code & 0x0FFFu));
}

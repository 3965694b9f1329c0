/* mjsoft regulator board: reference firmware for protocol v1, revision 2 (docs/protocol.md).
 *
 * Target: Arduino Uno / Nano (ATmega328P, 16 MHz), USB serial at 115200 8N1.
 * Six proportional pressure regulators (one per chamber pair), each commanded by an analog
 * voltage and reporting its outlet pressure on an analog monitor output:
 *   command  : PWM pins 3, 5, 6, 9, 10, 11 -> RC low-pass (e.g. 10 k / 10 uF) -> op-amp x2 -> 0..10 V
 *   monitor  : A0..A5 <- regulator monitor output scaled into 0..5 V
 * Channel k of the protocol is chamber pair k in the arm's order (l_11, l_12, l_13, l_21, ...).
 * 8-bit PWM gives REG_FULL_SCALE_PA / 255 (about 2 kPa) per step; fit an I2C DAC for finer steps.
 *
 * Safety: boots vented (all commands 0 V); vents and latches WATCHDOG when ARMED and no accepted
 * frame arrives for 250 ms; refuses (vents, latches LIMIT) any setpoint above P_MAX_PA; honours VENT
 * always; the AVR hardware watchdog resets a hung board (which then boots vented). Set P_MAX_PA to the arm's actuation.pressure_max (models/<arm>.toml): the host refuses to
 * arm a board whose ceiling differs. Hardware vent valves, if fitted, should open on 0 V.
 */
#include <avr/wdt.h>

#include "mjsoft_protocol.h"

#define N_CHANNELS 6
#define P_MAX_PA 300000L            /* hard ceiling, Pa: models/proto2.toml actuation.pressure_max */
#define REG_FULL_SCALE_PA 500000L   /* regulator pressure at full-scale command / monitor voltage */
#define FIRMWARE "mjsoft-uno-1.0"

static const uint8_t COMMAND_PIN[N_CHANNELS] = {3, 5, 6, 9, 10, 11};
static const uint8_t MONITOR_PIN[N_CHANNELS] = {A0, A1, A2, A3, A4, A5};

static mj_core core;
static char line[MJ_LINE_MAX + 2];    /* kept to MJ_LINE_MAX + 1 bytes: the core refuses a longer line */
static int line_len = 0;

static void write_host(const char *text, int len) { Serial.write((const uint8_t *)text, len); }

static void set_outputs(const long *pa, int n) {
  for (int i = 0; i < n; i++) {
    long p = pa[i] < 0 ? 0 : (pa[i] > P_MAX_PA ? P_MAX_PA : pa[i]);   /* belt and braces */
    analogWrite(COMMAND_PIN[i], (int)((p * 255L + REG_FULL_SCALE_PA / 2) / REG_FULL_SCALE_PA));
  }
}

static void measure(long *pa, int n) {
  for (int i = 0; i < n; i++) pa[i] = ((long)analogRead(MONITOR_PIN[i]) * REG_FULL_SCALE_PA) / 1023L;
}

void setup() {
  for (int i = 0; i < N_CHANNELS; i++) {
    pinMode(COMMAND_PIN[i], OUTPUT);
    analogWrite(COMMAND_PIN[i], 0);       /* vented before anything else */
  }
  Serial.begin(115200);
  core.firmware = FIRMWARE;
  core.n = N_CHANNELS;
  core.p_max = P_MAX_PA;
  core.write = write_host;
  core.output = set_outputs;
  core.measure = measure;
  mj_boot(&core, millis());
  /* Hardware watchdog: if this firmware ever hangs, the MCU resets and boots vented. (Optiboot,
   * as on the Uno, handles a watchdog reset; some old Nano bootloaders loop: update them.) */
  wdt_enable(WDTO_250MS);
}

void loop() {
  while (Serial.available() > 0) {
    char ch = (char)Serial.read();
    if (ch == '\n') {
      line[line_len] = 0;
      mj_handle_line(&core, line, line_len, millis());   /* an over-long line: NAK FORMAT, or a VENT */
      line_len = 0;
    } else if (line_len < MJ_LINE_MAX + 1) {
      line[line_len++] = ch;
    }
  }
  mj_tick(&core, millis());
  wdt_reset();
}

/* mjsoft wire protocol v1: the board side, plain C99 with no Arduino dependency.
 *
 * The sketch (mjsoft_regulator.ino) owns the serial port and the analog I/O; this core owns the
 * protocol: framing, CRC-16/CCITT-FALSE, the VENTED/ARMED/FAULT state machine and the watchdog.
 * It mirrors mjsoft/backends/fake_device.py (RegulatorCore); the specification is docs/protocol.md.
 * Pressures are integer pascals (long: 32 bits on AVR).
 */
#ifndef MJSOFT_PROTOCOL_H
#define MJSOFT_PROTOCOL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define MJ_PROTOCOL_VERSION 1
#define MJ_MAX_CHANNELS 8
#define MJ_LINE_MAX 160          /* bytes, terminator included */
#define MJ_WATCHDOG_MS 250UL     /* ARMED and no accepted frame for this long: vent, latch WATCHDOG */

enum mj_state { MJ_VENTED = 0, MJ_ARMED = 1, MJ_FAULT = 2 };

typedef void (*mj_write_fn)(const char *text, int len);          /* send bytes to the host */
typedef void (*mj_output_fn)(const long *setpoint_pa, int n);    /* drive the regulators */
typedef void (*mj_measure_fn)(long *pressure_pa, int n);         /* read the regulators' monitors */

typedef struct {
    const char *firmware;        /* no spaces */
    int n;                       /* channels */
    long p_max;                  /* hard ceiling, Pa */
    enum mj_state state;
    const char *fault;           /* "NONE", "WATCHDOG", "LIMIT" */
    int session;                 /* a HELLO was seen since boot */
    uint16_t last_seq;
    unsigned long last_valid_ms;
    long setpoint[MJ_MAX_CHANNELS];
    mj_write_fn write;
    mj_output_fn output;
    mj_measure_fn measure;
} mj_core;

uint16_t mj_crc16(const char *data, int len);

/* Power-on: vented, no session, fault cleared; outputs zero; announces BOOT. */
void mj_boot(mj_core *c, unsigned long now_ms);

/* One received line: the bytes before its LF (a CR may end it), modified in place; `line` must have
 * room for len + 1 bytes. A line longer than MJ_LINE_MAX may be passed cut at MJ_LINE_MAX + 1 bytes
 * (that is how the transport tells it was over-long). Writes exactly one reply, or none for an empty line. */
void mj_handle_line(mj_core *c, char *line, int len, unsigned long now_ms);

/* Call every loop: runs the watchdog. */
void mj_tick(mj_core *c, unsigned long now_ms);

#ifdef __cplusplus
}
#endif

#endif

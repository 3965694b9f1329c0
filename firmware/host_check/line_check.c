/* The protocol core (mjsoft_protocol.c) on a clock the caller sets: the C side of
 * tests/backends/conformance.json. Reads records "T_MS LEN\n" followed by LEN bytes (a line without
 * its LF) from stdin; for each it runs the watchdog at T_MS, hands the line to the core and writes the
 * reply (if any) then a line "=" to stdout. The regulators follow their setpoints at once (no lag), as
 * the Python core does with tau = 0, so an ACK's pressures are the setpoints held before the line.
 *
 * Usage: line_check [N_CHANNELS [P_MAX_PA [FIRMWARE]]]
 */
#include <stdio.h>
#include <stdlib.h>

#include "../mjsoft_regulator/mjsoft_protocol.h"

static long target[MJ_MAX_CHANNELS], held[MJ_MAX_CHANNELS];

static void write_host(const char *text, int len) { fwrite(text, 1, (size_t)len, stdout); }

static void set_outputs(const long *pa, int n) { for (int i = 0; i < n; i++) target[i] = pa[i]; }

static void measure(long *pa, int n) { for (int i = 0; i < n; i++) pa[i] = held[i]; }

int main(int argc, char **argv) {
    mj_core core = {0};
    static char line[4096];
    unsigned long t;
    int len;
    core.n = argc > 1 ? atoi(argv[1]) : 6;
    core.p_max = argc > 2 ? atol(argv[2]) : 300000L;
    core.firmware = argc > 3 ? argv[3] : "mjsoft-host-1.0";
    core.write = write_host;
    core.output = set_outputs;
    core.measure = measure;
    mj_boot(&core, 0);
    fputs("=\n", stdout);
    while (scanf("%lu %d", &t, &len) == 2 && len >= 0 && len < (int)sizeof line) {
        if (getchar() != '\n' || fread(line, 1, (size_t)len, stdin) != (size_t)len) return 2;
        line[len] = 0;
        mj_tick(&core, t);
        for (int i = 0; i < core.n; i++) held[i] = target[i];
        mj_handle_line(&core, line, len, t);
        fputs("=\n", stdout);
    }
    return 0;
}

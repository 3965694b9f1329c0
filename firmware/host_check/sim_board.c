/* Host build of the firmware's protocol core (mjsoft_protocol.c) with simulated regulators:
 * stdin/stdout instead of the UART, a first-order lag (tau 50 ms) instead of the regulators,
 * the real monotonic clock instead of millis(). tests/backends/test_backend_firmware.py drives it
 * through a pty with the real host code, exactly as it drives the Python fake board.
 *
 * Usage: sim_board [N_CHANNELS [P_MAX_PA [FIRMWARE]]]
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <poll.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>

#include "../mjsoft_regulator/mjsoft_protocol.h"

static double pressure[MJ_MAX_CHANNELS], target[MJ_MAX_CHANNELS];

static unsigned long now_ms(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (unsigned long)ts.tv_sec * 1000UL + (unsigned long)(ts.tv_nsec / 1000000L);
}

static void write_host(const char *text, int len) {
    while (len > 0) {
        ssize_t k = write(1, text, (size_t)len);
        if (k <= 0) return;
        text += k;
        len -= (int)k;
    }
}

static void set_outputs(const long *pa, int n) { for (int i = 0; i < n; i++) target[i] = (double)pa[i]; }

static void measure(long *pa, int n) { for (int i = 0; i < n; i++) pa[i] = lround(pressure[i]); }

int main(int argc, char **argv) {
    mj_core core = {0};
    char line[MJ_LINE_MAX + 2], buf[256];    /* a line is kept to MJ_LINE_MAX + 1 bytes: longer is refused */
    int len = 0;
    unsigned long last = now_ms();
    core.n = argc > 1 ? atoi(argv[1]) : 6;
    core.p_max = argc > 2 ? atol(argv[2]) : 300000L;
    core.firmware = argc > 3 ? argv[3] : "mjsoft-host-1.0";
    core.write = write_host;
    core.output = set_outputs;
    core.measure = measure;
    mj_boot(&core, now_ms());
    for (;;) {
        struct pollfd pfd = {0, POLLIN, 0};
        int ready = poll(&pfd, 1, 1);
        if (ready > 0) {
            ssize_t k = read(0, buf, sizeof buf);
            if (k <= 0) return 0;
            for (ssize_t i = 0; i < k; i++) {
                if (buf[i] == '\n') {
                    line[len] = 0;
                    mj_handle_line(&core, line, len, now_ms());
                    len = 0;
                } else if (len < MJ_LINE_MAX + 1) line[len++] = buf[i];
            }
        }
        unsigned long t = now_ms();
        double a = 1.0 - exp(-(double)(t - last) / 50.0);
        for (int i = 0; i < core.n; i++) pressure[i] += a * (target[i] - pressure[i]);
        last = t;
        mj_tick(&core, t);
    }
}

/* mjsoft wire protocol v1 (revision 2), board side. See mjsoft_protocol.h and docs/protocol.md. */
#include "mjsoft_protocol.h"

#include <string.h>

#define MAX_TOKENS (MJ_MAX_CHANNELS + 4)

uint16_t mj_crc16(const char *data, int len) {
    uint16_t crc = 0xFFFF;
    int i, b;
    for (i = 0; i < len; i++) {
        crc ^= (uint16_t)((uint8_t)data[i]) << 8;
        for (b = 0; b < 8; b++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

/* --- reply building (no printf: small on AVR) ------------------------------------------------ */
typedef struct { char buf[MJ_LINE_MAX + 8]; int len; } line_t;

static void put_str(line_t *l, const char *s) {
    while (*s && l->len < MJ_LINE_MAX) l->buf[l->len++] = *s++;
}

static void put_long(line_t *l, long v) {
    char tmp[12];
    int i = 0;
    unsigned long u;
    if (v < 0) { put_str(l, "-"); u = (unsigned long)(-v); } else u = (unsigned long)v;
    do { tmp[i++] = (char)('0' + (u % 10)); u /= 10; } while (u && i < 11);
    while (i-- > 0 && l->len < MJ_LINE_MAX) l->buf[l->len++] = tmp[i];
}

static void put_sep(line_t *l) { put_str(l, " "); }

static void finish(mj_core *c, line_t *l) {
    static const char hex[] = "0123456789ABCDEF";
    uint16_t crc = mj_crc16(l->buf, l->len);
    l->buf[l->len++] = '*';
    l->buf[l->len++] = hex[(crc >> 12) & 15];
    l->buf[l->len++] = hex[(crc >> 8) & 15];
    l->buf[l->len++] = hex[(crc >> 4) & 15];
    l->buf[l->len++] = hex[crc & 15];
    l->buf[l->len++] = '\n';
    c->write(l->buf, l->len);
}

static const char *state_name(const mj_core *c) {
    return c->state == MJ_ARMED ? "ARMED" : c->state == MJ_FAULT ? "FAULT" : "VENTED";
}

static void identity(mj_core *c, const char *kind, uint16_t seq) {
    line_t l = {{0}, 0};
    put_str(&l, kind); put_sep(&l); put_long(&l, seq); put_sep(&l);
    put_str(&l, c->firmware); put_sep(&l); put_long(&l, MJ_PROTOCOL_VERSION); put_sep(&l);
    put_long(&l, c->n); put_sep(&l); put_long(&l, c->p_max);
    finish(c, &l);
}

static void ack(mj_core *c, uint16_t seq) {
    long p[MJ_MAX_CHANNELS];
    int i;
    line_t l = {{0}, 0};
    c->measure(p, c->n);
    put_str(&l, "ACK "); put_long(&l, seq); put_sep(&l);
    put_str(&l, state_name(c)); put_sep(&l); put_str(&l, c->fault);
    for (i = 0; i < c->n; i++) { put_sep(&l); put_long(&l, p[i] < 0 ? 0 : p[i]); }
    finish(c, &l);
}

static void nak(mj_core *c, uint16_t seq, const char *reason) {
    line_t l = {{0}, 0};
    put_str(&l, "NAK "); put_long(&l, seq); put_sep(&l); put_str(&l, reason); put_sep(&l);
    put_str(&l, state_name(c)); put_sep(&l); put_str(&l, c->fault);
    finish(c, &l);
}

/* --- state ---------------------------------------------------------------------------------- */
static void vent(mj_core *c, const char *fault) {
    int i;
    for (i = 0; i < c->n; i++) c->setpoint[i] = 0;
    c->output(c->setpoint, c->n);
    if (fault) { c->state = MJ_FAULT; c->fault = fault; }
    else if (c->state != MJ_FAULT) c->state = MJ_VENTED;
}

void mj_boot(mj_core *c, unsigned long now_ms) {
    if (c->n > MJ_MAX_CHANNELS) c->n = MJ_MAX_CHANNELS;
    c->state = MJ_VENTED;
    c->fault = "NONE";
    c->session = 0;
    c->last_seq = 0;
    c->last_valid_ms = now_ms;
    vent(c, 0);
    identity(c, "BOOT", 0);
}

void mj_tick(mj_core *c, unsigned long now_ms) {
    if (c->state == MJ_ARMED && now_ms - c->last_valid_ms > MJ_WATCHDOG_MS) vent(c, "WATCHDOG");
}

/* Decimal digits only (at least one). The value saturates at `cap` (a longer number is simply large). */
static int parse_digits(const char *s, long cap, long *out, int max_digits) {
    long v = 0;
    int k = 0;
    if (!*s) return 0;
    for (; *s; s++, k++) {
        if (*s < '0' || *s > '9' || (max_digits && k >= max_digits)) return 0;
        if (v <= cap) v = v * 10 + (*s - '0');
        if (v > cap) v = cap + 1;
    }
    *out = v;
    return 1;
}

static int parse_seq(const char *s, long *out) {
    return parse_digits(s, 65536L, out, 10) && *out < 65536L;
}

static int hexval(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    return -1;
}

static int seq_newer(uint16_t seq, uint16_t last) {
    uint16_t d = (uint16_t)(seq - last);
    return d != 0 && d < 32768U;
}

static int is_word(const char *s) {          /* [A-Z][A-Z_]* */
    if (*s < 'A' || *s > 'Z') return 0;
    for (; *s; s++) if (!((*s >= 'A' && *s <= 'Z') || *s == '_')) return 0;
    return 1;
}

/* Checks a frame (docs/protocol.md, rule 3) and splits it in place: the token count (pointers to the
 * first MAX_TOKENS), -1 for a bad CRC, -2 for a bad format; *seq gets the sequence number. */
static int split(char *line, int len, char **tok, long *seq) {
    int star = -1, i, n = 0, v, start = 1;
    uint16_t want = 0;
    for (i = len - 1; i >= 0; i--) if (line[i] == '*') { star = i; break; }
    if (star < 0 || len - star - 1 != 4) return -2;
    for (i = star + 1; i < len; i++) {
        if ((v = hexval(line[i])) < 0) return -2;
        want = (uint16_t)((want << 4) | (uint16_t)v);
    }
    if (mj_crc16(line, star) != want) return -1;
    line[star] = 0;
    for (i = 0; i <= star; i++) {
        char ch = line[i];
        if (i == star || ch == ' ') {
            if (start) return -2;                   /* an empty token: double space, leading space */
            line[i] = 0;
            start = 1;
        } else if (ch <= ' ' || ch > '~') {
            return -2;
        } else if (start) {
            if (n < MAX_TOKENS) tok[n] = line + i;
            n++;
            start = 0;
        }
    }
    if (n < 2 || !is_word(tok[0]) || !parse_seq(tok[1], seq)) return -2;
    return n;
}

static int is_vent(const char *line, int len) {
    return len >= 4 && strncmp(line, "VENT", 4) == 0
           && (len == 4 || line[4] == ' ' || line[4] == '*' || line[4] == '\r');
}

/* The order of the checks is docs/protocol.md's "Processing a line"; fake_device.py's RegulatorCore
 * follows the same order, and tests/backends/conformance.json holds both to it. */
void mj_handle_line(mj_core *c, char *line, int len, unsigned long now_ms) {
    char *tok[MAX_TOKENS];
    long seq = 0, v[MJ_MAX_CHANNELS], proto = 0;
    int n, i, want, any = 0, over = 0, over_long;
    if (len > 0 && line[len - 1] == '\n') len--;
    over_long = len + 1 > MJ_LINE_MAX;                                  /* CR counts, LF counts */
    if (len == 0 || (len == 1 && line[0] == '\r')) return;              /* 1: empty line, no reply */
    if (len > 0 && line[len - 1] == '\r') len--;
    line[len] = 0;
    if (is_vent(line, len)) {                                           /* 2: VENT always vents */
        vent(c, 0);
        if (over_long || split(line, len, tok, &seq) < 2) seq = 0;
        ack(c, (uint16_t)seq);
        return;
    }
    if (over_long) { nak(c, 0, "FORMAT"); return; }                     /* 3: length, CRC, format */
    n = split(line, len, tok, &seq);
    if (n == -1) { nak(c, 0, "CRC"); return; }
    if (n < 0) { nak(c, 0, "FORMAT"); return; }
    if (strcmp(tok[0], "HELLO") == 0) {                                 /* 4: HELLO */
        if (n != 3 || !parse_digits(tok[2], 65535L, &proto, 0)) { nak(c, (uint16_t)seq, "FORMAT"); return; }
        vent(c, 0);
        c->session = proto == MJ_PROTOCOL_VERSION;
        c->last_seq = (uint16_t)seq;
        c->last_valid_ms = now_ms;
        identity(c, "ID", (uint16_t)seq);
        return;
    }
    if (strcmp(tok[0], "ARM") && strcmp(tok[0], "SET") && strcmp(tok[0], "HB") && strcmp(tok[0], "CLEAR")) {
        nak(c, (uint16_t)seq, "UNKNOWN"); return;                       /* 5 */
    }
    if (!c->session) { nak(c, (uint16_t)seq, "NO_SESSION"); return; }  /* 6 */
    if (!seq_newer((uint16_t)seq, c->last_seq)) { nak(c, (uint16_t)seq, "SEQ"); return; }   /* 7 */
    want = strcmp(tok[0], "SET") == 0 ? c->n : 0;                       /* 8: arguments */
    if (n - 2 != want) { nak(c, (uint16_t)seq, "FORMAT"); return; }
    for (i = 0; i < want; i++) {
        if (!parse_digits(tok[2 + i], c->p_max, &v[i], 0)) { nak(c, (uint16_t)seq, "FORMAT"); return; }
        if (v[i] > c->p_max) over = 1;
        if (v[i] > 0) any = 1;
    }
    if (over) { vent(c, "LIMIT"); nak(c, (uint16_t)seq, "LIMIT"); return; }             /* 9 */
    if (c->state == MJ_FAULT && (want || strcmp(tok[0], "ARM") == 0)) {                 /* 10 */
        nak(c, (uint16_t)seq, "FAULT"); return;
    }
    if (want && c->state != MJ_ARMED && any) { nak(c, (uint16_t)seq, "NOT_ARMED"); return; }   /* 11 */
    c->last_seq = (uint16_t)seq;                                        /* 12: accepted */
    c->last_valid_ms = now_ms;
    if (strcmp(tok[0], "CLEAR") == 0 && c->state == MJ_FAULT) { c->state = MJ_VENTED; c->fault = "NONE"; }
    else if (strcmp(tok[0], "ARM") == 0) c->state = MJ_ARMED;
    else if (want && c->state == MJ_ARMED) {
        for (i = 0; i < c->n; i++) c->setpoint[i] = v[i];
        c->output(c->setpoint, c->n);
    }
    ack(c, (uint16_t)seq);
}

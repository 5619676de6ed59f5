/* A reference device loop for the risefly rig protocol (docs/rig_protocol.md), for a microcontroller.
 *
 * One measurement frame per period, each valid command frame applied (clipped), a watchdog that
 * latches the safe command when commands stop. The four hardware hooks at the top are the port:
 * replace them with the board's timer, encoder, PWM and UART calls. Built with -DRISEFLY_HOST_TEST
 * the hooks use stdin/stdout, which is how tests/test_rig_firmware.py checks it against risefly.
 */
#include <stdint.h>
#include <string.h>

#define N_MEAS 2
#define N_CMD 2
#define PERIOD_US 2000u      /* 500 Hz */
#define WATCHDOG_US 100000u  /* 100 ms */
static const float LIMIT[N_CMD] = {24.0f, 24.0f}; /* Table 3.4: +-24 V */
static const float SAFE[N_CMD] = {0.0f, 0.0f};

/* ---- hardware hooks ---------------------------------------------------------------------------- */
uint32_t hw_micros(void);
void hw_read_sensors(float y[N_MEAS]);      /* e.g. encoder rates in deg/s */
void hw_set_outputs(const float u[N_CMD]);  /* e.g. motor voltages */
int hw_uart_getc(void);                     /* next received byte, or -1 if none */
void hw_uart_write(const uint8_t *p, int n);

/* ---- protocol ------------------------------------------------------------------------------------ */
uint16_t crc16_mcrf4xx(const uint8_t *p, int len) {
    uint16_t crc = 0xFFFF;
    while (len--) {
        crc ^= *p++;
        for (int i = 0; i < 8; i++) crc = (crc & 1) ? (crc >> 1) ^ 0x8408 : crc >> 1;
    }
    return crc;
}

static void put32(uint8_t *p, uint32_t v) { for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i)); }
static uint32_t get32(const uint8_t *p) { return p[0] | p[1] << 8 | p[2] << 16 | (uint32_t)p[3] << 24; }

int encode_measurement(uint8_t *out, uint32_t seq, uint32_t t_us, const float *y, uint8_t flags) {
    out[0] = 0xA5; out[1] = 0x5A; out[2] = 1; out[3] = 1; out[4] = N_MEAS; out[5] = flags;
    put32(out + 6, seq);
    put32(out + 10, t_us);
    memcpy(out + 14, y, 4 * N_MEAS); /* little-endian float32 on the usual MCUs */
    uint16_t crc = crc16_mcrf4xx(out + 2, 12 + 4 * N_MEAS);
    out[14 + 4 * N_MEAS] = crc & 0xFF;
    out[15 + 4 * N_MEAS] = crc >> 8;
    return 16 + 4 * N_MEAS;
}

/* Byte-wise command parser: returns 1 when buf holds a valid command frame (u, armed filled). */
#define CMD_SIZE (16 + 4 * N_CMD)
static uint8_t rx[CMD_SIZE];
static int rx_len = 0;
int parse_byte(uint8_t b, float u[N_CMD], int *armed) {
    if (rx_len == 0 && b != 0xA5) return 0;
    if (rx_len == 1 && b != 0x5A) { rx_len = (b == 0xA5); return 0; }
    rx[rx_len++] = b;
    if (rx_len == 5 && (rx[2] != 1 || rx[3] != 2 || rx[4] != N_CMD)) { rx_len = 0; return 0; }
    if (rx_len < CMD_SIZE) return 0;
    rx_len = 0;
    uint16_t crc = rx[CMD_SIZE - 2] | rx[CMD_SIZE - 1] << 8;
    if (crc16_mcrf4xx(rx + 2, CMD_SIZE - 4) != crc) return 0; /* never act on a bad frame */
    memcpy(u, rx + 14, 4 * N_CMD);
    *armed = rx[5] & 1;
    (void)get32;
    return 1;
}

/* ---- the device loop ----------------------------------------------------------------------------- */
void device_loop(long periods) {
    uint32_t seq = 0, next = hw_micros(), last_cmd = 0;
    int armed = 0, tripped = 0;
    float u[N_CMD], cmd[N_CMD], y[N_MEAS];
    uint8_t frame[16 + 4 * N_MEAS];
    memcpy(u, SAFE, sizeof u);
    hw_set_outputs(u); /* the safe state is set before anything else */
    while (periods--) {
        while ((int32_t)(hw_micros() - next) < 0) {
            int c, a;
            while ((c = hw_uart_getc()) >= 0) {
                if (!parse_byte((uint8_t)c, cmd, &a)) continue;
                last_cmd = hw_micros();
                if (!a) tripped = 0; /* ARMED = 0 clears a latched watchdog */
                armed = a && !tripped;
                for (int i = 0; i < N_CMD; i++) {
                    float v = armed ? cmd[i] : SAFE[i];
                    if (v != v) v = SAFE[i]; /* NaN */
                    u[i] = v > LIMIT[i] ? LIMIT[i] : v < -LIMIT[i] ? -LIMIT[i] : v;
                }
                hw_set_outputs(u);
            }
        }
        if (armed && hw_micros() - last_cmd > WATCHDOG_US) { /* commands stopped: safe, latched */
            armed = 0; tripped = 1;
            memcpy(u, SAFE, sizeof u);
            hw_set_outputs(u);
        }
        hw_read_sensors(y);
        int n = encode_measurement(frame, seq++, next, y, (uint8_t)(armed | tripped << 1));
        hw_uart_write(frame, n);
        next += PERIOD_US;
    }
}

#ifdef RISEFLY_HOST_TEST
/* Host build for the tests: a virtual clock that advances one period per poll of an empty input,
 * sensors echo the applied outputs, frames go to stdout, commands come from stdin, applied outputs
 * are reported on stderr. */
#include <stdio.h>
static uint32_t now_us = 0;
static float applied[N_CMD];
uint32_t hw_micros(void) { return now_us; }
void hw_read_sensors(float y[N_MEAS]) { for (int i = 0; i < N_MEAS; i++) y[i] = applied[i] * 0.5f + (float)i; }
void hw_set_outputs(const float u[N_CMD]) {
    memcpy(applied, u, sizeof applied);
    fprintf(stderr, "applied %u %.6g %.6g\n", now_us, u[0], u[1]);
}
int hw_uart_getc(void) {
    int c = getchar();
    if (c == EOF) now_us += 1000; /* nothing received: time passes */
    return c == EOF ? -1 : c;
}
void hw_uart_write(const uint8_t *p, int n) { fwrite(p, 1, n, stdout); fflush(stdout); }
int main(int argc, char **argv) {
    (void)argv;
    device_loop(argc > 1 ? 200 : 3);
    return 0;
}
#endif

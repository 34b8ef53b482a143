/* Host build of the firmware: the portable protocol + safety + device code of firmware/src,
 * behind a pseudo-terminal, with simulated sensors, so that tusk's host side can be tested
 * against the microcontroller logic itself (the way Klipper runs its MCU code on the host).
 *
 *   peer [--rate HZ] [--watchdog-ms MS] [--limit DEG] [--trim DEG] [--servo-tau-ms MS]
 *        [--clock-start-us US] [--link PATH] [--fault flip|drop|partial|garbage]
 *        [--fault-every N] [--seed N] [--duration-s S] [--stall-at-s S --stall-s S]
 *
 * Prints "PTY <path>" on stdout once the pseudo-terminal is ready, then runs until SIGTERM,
 * SIGINT or --duration-s. With --link it also creates a symlink PATH -> <path> (removed on
 * exit), standing in for a stable device name such as /dev/serial/by-id/...
 *
 * Simulated sensors (exact in float32, so a test can tell any corrupted value):
 *   probe_pa[k] = 10 (k + 1) + 0.25 (seq mod 1000)
 *   tap_pa[k]   = -5 (k + 1) + servo_deg[k mod 4]
 *   servo_deg   = output, or a first-order lag toward it with --servo-tau-ms
 * Faults (--fault, every N-th frame written): flip one bit, drop one byte, write only part
 * of the frame (losing its delimiter), or add 1..40 random bytes after it.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "../src/tusk_device.h"

typedef enum { FAULT_NONE, FAULT_FLIP, FAULT_DROP, FAULT_PARTIAL, FAULT_GARBAGE } fault_t;

typedef struct {
    int fd;
    uint8_t pending[4 * TUSK_MAX_WIRE]; /* tail of a partly written frame */
    size_t pending_len;
    fault_t fault;
    unsigned fault_every;
    unsigned frames_written;
    uint32_t rng;
    float servo_deg[TUSK_N_SERVO];
    double servo_tau_s;
    double sample_period_s;
    uint32_t clock_start_us;
    struct timespec t0;
} peer_t;

static volatile sig_atomic_t stop_requested = 0;

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

static uint32_t xorshift(peer_t *p)
{
    uint32_t x = p->rng;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    return p->rng = x;
}

static double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static uint32_t peer_micros(void *ctx)
{
    peer_t *p = ctx;
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    int64_t us = (int64_t)(ts.tv_sec - p->t0.tv_sec) * 1000000 +
                 (ts.tv_nsec - p->t0.tv_nsec) / 1000;
    return p->clock_start_us + (uint32_t)us;
}

/* Write what the kernel takes now; keep the rest for later. Returns 0 if nothing could be
 * queued (the frame is then dropped whole). */
static int raw_write(peer_t *p, const uint8_t *buf, size_t len)
{
    if (p->pending_len > 0) {
        ssize_t n = write(p->fd, p->pending, p->pending_len);
        if (n > 0) {
            memmove(p->pending, p->pending + n, p->pending_len - (size_t)n);
            p->pending_len -= (size_t)n;
        }
        if (p->pending_len > 0) {
            return 0; /* still backed up: drop, never block */
        }
    }
    ssize_t n = write(p->fd, buf, len);
    if (n < 0) {
        return 0;
    }
    if ((size_t)n < len && len - (size_t)n <= sizeof p->pending) {
        memcpy(p->pending, buf + n, len - (size_t)n);
        p->pending_len = len - (size_t)n;
    }
    return 1;
}

static int peer_write(void *ctx, const uint8_t *wire, size_t len)
{
    peer_t *p = ctx;
    uint8_t buf[2 * TUSK_MAX_WIRE + 64];
    memcpy(buf, wire, len);
    ++p->frames_written;
    if (p->fault != FAULT_NONE && p->frames_written % p->fault_every == 0) {
        size_t at = xorshift(p) % len;
        switch (p->fault) {
        case FAULT_FLIP:
            buf[at] ^= (uint8_t)(1u << (xorshift(p) % 8u));
            break;
        case FAULT_DROP:
            memmove(buf + at, buf + at + 1, len - at - 1);
            --len;
            break;
        case FAULT_PARTIAL:
            len = 1 + xorshift(p) % (len - 1);
            break;
        case FAULT_GARBAGE: {
            size_t extra = 1 + xorshift(p) % 40u;
            for (size_t k = 0; k < extra; ++k) {
                buf[len + k] = (uint8_t)xorshift(p);
            }
            len += extra;
            break;
        }
        default:
            break;
        }
    }
    return raw_write(p, buf, len);
}

static void peer_actuate(void *ctx, const float output_deg[TUSK_N_SERVO])
{
    (void)ctx;
    (void)output_deg; /* the servo model advances once per sample, in peer_sample */
}

static int peer_sample(void *ctx, const float output_deg[TUSK_N_SERVO], tusk_sensor_t *s)
{
    peer_t *p = ctx;
    for (unsigned i = 0; i < TUSK_N_SERVO; ++i) {
        if (p->servo_tau_s > 0.0) {
            float a = (float)(1.0 - exp(-p->sample_period_s / p->servo_tau_s));
            p->servo_deg[i] += a * (output_deg[i] - p->servo_deg[i]);
        } else {
            p->servo_deg[i] = output_deg[i];
        }
        s->servo_deg[i] = p->servo_deg[i];
    }
    for (unsigned k = 0; k < TUSK_N_PROBE; ++k) {
        s->probe_pa[k] = 10.0f * (float)(k + 1) + 0.25f * (float)(s->seq % 1000u);
    }
    for (unsigned k = 0; k < TUSK_N_TAP; ++k) {
        s->tap_pa[k] = -5.0f * (float)(k + 1) + s->servo_deg[k % TUSK_N_SERVO];
    }
    return 0;
}

static int open_pty(char *path, size_t cap)
{
    int fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (fd < 0 || grantpt(fd) != 0 || unlockpt(fd) != 0 || ptsname_r(fd, path, cap) != 0) {
        return -1;
    }
    /* raw mode on the slave before anyone opens it: no echo, no line editing */
    int slave = open(path, O_RDWR | O_NOCTTY);
    if (slave < 0) {
        return -1;
    }
    struct termios tio;
    tcgetattr(slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(slave, TCSANOW, &tio);
    /* keep the slave open so the master does not see a hang-up while the host reconnects */
    fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
    return fd;
}

static void usage(void)
{
    fprintf(stderr, "usage: peer [--rate HZ] [--watchdog-ms MS] [--limit DEG] [--trim DEG]\n"
                    "            [--servo-tau-ms MS] [--clock-start-us US] [--link PATH]\n"
                    "            [--fault flip|drop|partial|garbage] [--fault-every N]\n"
                    "            [--seed N] [--duration-s S] [--stall-at-s S --stall-s S]\n");
    exit(2);
}

int main(int argc, char **argv)
{
    double rate_hz = 400.0, watchdog_ms = 50.0, limit_deg = 25.0, trim_deg = 0.0;
    double duration_s = 0.0, stall_at_s = -1.0, stall_s = 0.0;
    const char *link_path = NULL;
    peer_t p;
    memset(&p, 0, sizeof p);
    p.rng = 12345u;
    p.fault_every = 5;
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!v) {
            usage();
        }
        ++i;
        if (!strcmp(a, "--rate")) rate_hz = atof(v);
        else if (!strcmp(a, "--watchdog-ms")) watchdog_ms = atof(v);
        else if (!strcmp(a, "--limit")) limit_deg = atof(v);
        else if (!strcmp(a, "--trim")) trim_deg = atof(v);
        else if (!strcmp(a, "--servo-tau-ms")) p.servo_tau_s = atof(v) / 1000.0;
        else if (!strcmp(a, "--clock-start-us")) p.clock_start_us = (uint32_t)strtoull(v, NULL, 10);
        else if (!strcmp(a, "--link")) link_path = v;
        else if (!strcmp(a, "--seed")) p.rng = (uint32_t)strtoul(v, NULL, 10) | 1u;
        else if (!strcmp(a, "--fault-every")) p.fault_every = (unsigned)atoi(v);
        else if (!strcmp(a, "--duration-s")) duration_s = atof(v);
        else if (!strcmp(a, "--stall-at-s")) stall_at_s = atof(v);
        else if (!strcmp(a, "--stall-s")) stall_s = atof(v);
        else if (!strcmp(a, "--fault")) {
            p.fault = !strcmp(v, "flip") ? FAULT_FLIP : !strcmp(v, "drop") ? FAULT_DROP
                    : !strcmp(v, "partial") ? FAULT_PARTIAL : !strcmp(v, "garbage") ? FAULT_GARBAGE
                    : FAULT_NONE;
            if (p.fault == FAULT_NONE) usage();
        } else usage();
    }
    if (rate_hz <= 0.0 || watchdog_ms <= 0.0 || p.fault_every == 0) {
        usage();
    }

    char path[128];
    p.fd = open_pty(path, sizeof path);
    if (p.fd < 0) {
        perror("peer: pseudo-terminal");
        return 1;
    }
    if (link_path) {
        unlink(link_path);
        if (symlink(path, link_path) != 0) {
            perror("peer: symlink");
            return 1;
        }
    }
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);
    clock_gettime(CLOCK_MONOTONIC, &p.t0);

    tusk_device_config_t cfg;
    memset(&cfg, 0, sizeof cfg);
    for (unsigned i = 0; i < TUSK_N_SERVO; ++i) {
        cfg.safety.lower_deg[i] = (float)-limit_deg;
        cfg.safety.upper_deg[i] = (float)limit_deg;
        cfg.safety.trim_deg[i] = (float)trim_deg;
        p.servo_deg[i] = (float)trim_deg;
    }
    cfg.safety.watchdog_us = (uint32_t)(watchdog_ms * 1000.0);
    cfg.sensor_period_us = (uint32_t)(1e6 / rate_hz + 0.5);
    p.sample_period_s = 1.0 / rate_hz;
    cfg.firmware_id = "tusk-peer-c";
    tusk_port_t port = {peer_write, peer_sample, peer_actuate, peer_micros, &p};
    tusk_device_t dev;
    if (tusk_device_init(&dev, &cfg, &port, peer_micros(&p)) != 0) {
        fprintf(stderr, "peer: invalid limits, trim or watchdog\n");
        return 2;
    }
    printf("PTY %s\n", path);
    fflush(stdout);

    double start = mono_s();
    int stalled = 0;
    while (!stop_requested) {
        double elapsed = mono_s() - start;
        if (duration_s > 0.0 && elapsed >= duration_s) {
            break;
        }
        if (!stalled && stall_at_s >= 0.0 && elapsed >= stall_at_s) {
            stalled = 1; /* the MCU stops reading and writing, as if busy or wedged */
            struct timespec ts = {(time_t)stall_s, (long)(fmod(stall_s, 1.0) * 1e9)};
            nanosleep(&ts, NULL);
        }
        uint32_t wait_us = tusk_device_due_in_us(&dev, peer_micros(&p));
        struct timespec timeout = {(time_t)(wait_us / 1000000u), (long)(wait_us % 1000000u) * 1000L};
        struct pollfd pfd = {p.fd, POLLIN, 0};
        int ready = ppoll(&pfd, 1, &timeout, NULL);
        if (ready > 0 && (pfd.revents & POLLIN)) {
            uint8_t buf[4096];
            ssize_t n = read(p.fd, buf, sizeof buf);
            if (n > 0) {
                tusk_device_rx(&dev, buf, (size_t)n, peer_micros(&p));
            }
        } else if (ready < 0 && errno != EINTR) {
            perror("peer: poll");
            break;
        }
        tusk_device_poll(&dev, peer_micros(&p));
    }
    if (link_path) {
        unlink(link_path);
    }
    fprintf(stderr, "peer: sent %u frames, dropped %u, rx_bad %u, overruns %u\n",
            (unsigned)dev.seq, (unsigned)dev.tx_dropped, (unsigned)dev.rx_bad,
            (unsigned)dev.overruns);
    close(p.fd);
    return 0;
}

/*
 * pivot-sitl - the firmware as a native process (software in the loop).
 *
 * Links: MAVLink on a TCP server (up to APP_MAV_CHANNELS ground stations),
 * CAN on a TCP server carrying the compact framing of core/pcf.h. Both on
 * loopback. --lockstep (default) steps on the plant's SIM_TICK frames;
 * --realtime steps on CLOCK_MONOTONIC at --rate-hz.
 */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "app.h"
#include "hal.h"
#include "pcf.h"
#include "posix_storage.h"

#define TX_CAP (256u * 1024u)
#define CAN_RT_SNDBUF (16 * 1024) /* real time: the CAN socket's send buffer (the kernel doubles it) */

typedef struct {
    int fd;
} client_t;

static app_t g_app;
static client_t g_mav[APP_MAV_CHANNELS];
static int g_can_fd = -1;
static bool g_lockstep = true;
static volatile sig_atomic_t g_stop = 0;

static uint8_t g_mav_tx[TX_CAP];
static size_t g_mav_tx_len;
static uint8_t g_can_tx[TX_CAP];
static size_t g_can_tx_len;
/* where each queued CAN frame ends in g_can_tx: a write that stops short
 * drops the frames not sent completely, and the app counts them */
#define CAN_TX_FRAMES 64u
static size_t g_can_tx_end[CAN_TX_FRAMES];
static size_t g_can_tx_frames;
static uint32_t g_tx_dropped; /* MAVLink writes a ground station did not take in full */

/* ---- HAL ---------------------------------------------------------------- */

int hal_mavlink_write(const uint8_t *buf, size_t len)
{
    if (g_mav_tx_len + len > TX_CAP) {
        g_tx_dropped++;
        return HAL_EFULL;
    }
    memcpy(&g_mav_tx[g_mav_tx_len], buf, len);
    g_mav_tx_len += len;
    return HAL_OK;
}

/* HAL_EFULL (counted by the app) when the queue cannot take the frame. */
int hal_can_send(uint16_t id, const uint8_t *data, uint8_t dlc)
{
    if (g_can_tx_len + PCF_MAX_FRAME > TX_CAP || g_can_tx_frames >= CAN_TX_FRAMES) {
        return HAL_EFULL;
    }
    const size_t n = pcf_encode(id, data, dlc, &g_can_tx[g_can_tx_len]);
    if (n == 0u) {
        return HAL_ERANGE;
    }
    g_can_tx_len += n;
    g_can_tx_end[g_can_tx_frames++] = g_can_tx_len;
    return HAL_OK;
}

/* ---- sockets ------------------------------------------------------------ */

static void close_fd(int *fd)
{
    if (*fd >= 0) {
        close(*fd);
        *fd = -1;
    }
}

/* Blocking write of all bytes (lockstep: nothing may be lost); in real time a
 * peer that cannot take them misses the rest of this write. Returns the bytes
 * written, or -1 when the connection failed. */
static ssize_t write_all(int fd, const uint8_t *p, size_t n)
{
    size_t sent = 0;
    while (sent < n) {
        const ssize_t w = send(fd, p + sent, n - sent, MSG_NOSIGNAL | (g_lockstep ? 0 : MSG_DONTWAIT));
        if (w < 0) {
            if (errno == EINTR) {
                continue;
            }
            if (errno == EAGAIN || errno == EWOULDBLOCK) {
                break;
            }
            return -1;
        }
        sent += (size_t)w;
    }
    return (ssize_t)sent;
}

/* The queued CAN frames that did not leave completely (sent bytes of them). */
static uint32_t can_frames_unsent(size_t sent)
{
    uint32_t n = 0;
    for (size_t i = 0; i < g_can_tx_frames; i++) {
        if (g_can_tx_end[i] > sent) {
            n++;
        }
    }
    return n;
}

static void flush_tx(void)
{
    if (g_mav_tx_len > 0u) {
        for (unsigned c = 0; c < APP_MAV_CHANNELS; c++) {
            if (g_mav[c].fd < 0) {
                continue;
            }
            const ssize_t w = write_all(g_mav[c].fd, g_mav_tx, g_mav_tx_len);
            if (w < 0) {
                close_fd(&g_mav[c].fd);
            } else if ((size_t)w < g_mav_tx_len) {
                g_tx_dropped++;
            }
        }
        g_mav_tx_len = 0;
    }
    if (g_can_tx_len > 0u) {
        /* no peer: the frames go nowhere, as on a bus with no other node */
        if (g_can_fd >= 0) {
            const ssize_t w = write_all(g_can_fd, g_can_tx, g_can_tx_len);
            if (w < 0) {
                close_fd(&g_can_fd);
            } else {
                app_count_can_tx_dropped(&g_app, can_frames_unsent((size_t)w));
            }
        }
        g_can_tx_len = 0;
        g_can_tx_frames = 0;
    }
}

static int listen_on(const char *what, uint16_t port, uint16_t *bound)
{
    const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0) {
        fprintf(stderr, "pivot-sitl: error: %s socket: %s\n", what, strerror(errno));
        return -1;
    }
    const int one = 1;
    (void)setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (bind(fd, (struct sockaddr *)&a, sizeof a) != 0) {
        if (errno == EADDRINUSE) {
            fprintf(stderr, "pivot-sitl: error: %s port %u on 127.0.0.1 is in use\n", what, port);
        } else {
            fprintf(stderr, "pivot-sitl: error: %s bind 127.0.0.1:%u: %s\n", what, port,
                    strerror(errno));
        }
        close(fd);
        return -1;
    }
    if (listen(fd, 4) != 0) {
        fprintf(stderr, "pivot-sitl: error: %s listen: %s\n", what, strerror(errno));
        close(fd);
        return -1;
    }
    socklen_t len = sizeof a;
    getsockname(fd, (struct sockaddr *)&a, &len);
    *bound = ntohs(a.sin_port);
    return fd;
}

static int accept_client(int lfd)
{
    const int fd = accept4(lfd, NULL, NULL, SOCK_CLOEXEC);
    if (fd >= 0) {
        const int one = 1;
        (void)setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    }
    return fd;
}

static uint64_t mono_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

/* ---- CAN receive: frames are fed until a tick becomes pending ----------- */

static pcf_decoder_t g_pcf;
static uint8_t g_can_rx[8192];
static size_t g_can_rx_len;
static size_t g_can_rx_pos;

static void feed_can(void)
{
    while (g_can_rx_pos < g_can_rx_len && !(g_lockstep && app_tick_pending(&g_app))) {
        pcf_frame_t f;
        if (pcf_feed(&g_pcf, g_can_rx[g_can_rx_pos++], &f) == 1) {
            app_on_can_frame(&g_app, f.id, f.data, f.dlc);
        }
    }
    app_count_can_bad(&g_app, g_pcf.bad_frames);
    g_pcf.bad_frames = 0;
}

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    return -1;
}

static int parse_key(const char *hex, uint8_t key[32])
{
    if (strlen(hex) != 64u) {
        return -1;
    }
    for (size_t i = 0; i < 32u; i++) {
        const int hi = hexval(hex[2 * i]);
        const int lo = hexval(hex[2 * i + 1]);
        if (hi < 0 || lo < 0) {
            return -1;
        }
        key[i] = (uint8_t)(hi * 16 + lo);
    }
    return 0;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: pivot-sitl [--mavlink-port P] [--can tcp:127.0.0.1:P] [--lockstep|--realtime]\n"
            "                  [--rate-hz N] [--params FILE] [--signing-key HEX64] [--mlock]\n"
            "  port 0 picks a free port; the bound ports are printed on stdout.\n");
}

static int parse_can(const char *s, uint16_t *port)
{
    const char *pre = "tcp:127.0.0.1:";
    if (strncmp(s, pre, strlen(pre)) != 0) {
        fprintf(stderr, "pivot-sitl: error: --can %s: expected tcp:127.0.0.1:PORT (loopback only)\n", s);
        return -1;
    }
    char *end = NULL;
    const long p = strtol(s + strlen(pre), &end, 10);
    if (end == NULL || *end != '\0' || p < 0 || p > 65535) {
        fprintf(stderr, "pivot-sitl: error: --can %s: bad port\n", s);
        return -1;
    }
    *port = (uint16_t)p;
    return 0;
}

int main(int argc, char **argv)
{
    long mav_port = 5760;
    uint16_t can_port = 5761;
    long rate_hz = 200;
    const char *params_file = NULL;
    const char *signing_hex = NULL;
    bool lock_memory = false;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const bool has = i + 1 < argc;
        if (strcmp(a, "--mavlink-port") == 0 && has) {
            mav_port = strtol(argv[++i], NULL, 10);
        } else if (strcmp(a, "--can") == 0 && has) {
            if (parse_can(argv[++i], &can_port) != 0) {
                return 2;
            }
        } else if (strcmp(a, "--lockstep") == 0) {
            g_lockstep = true;
        } else if (strcmp(a, "--realtime") == 0) {
            g_lockstep = false;
        } else if (strcmp(a, "--rate-hz") == 0 && has) {
            rate_hz = strtol(argv[++i], NULL, 10);
        } else if (strcmp(a, "--params") == 0 && has) {
            params_file = argv[++i];
        } else if (strcmp(a, "--signing-key") == 0 && has) {
            signing_hex = argv[++i];
        } else if (strcmp(a, "--mlock") == 0) {
            lock_memory = true;
        } else if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage();
            return 0;
        } else {
            fprintf(stderr, "pivot-sitl: error: unknown or incomplete argument '%s'\n", a);
            usage();
            return 2;
        }
    }
    if (mav_port < 0 || mav_port > 65535) {
        fprintf(stderr, "pivot-sitl: error: --mavlink-port %ld: bad port\n", mav_port);
        return 2;
    }
    if (rate_hz < 10 || rate_hz > 2000) {
        fprintf(stderr, "pivot-sitl: error: --rate-hz %ld: must be 10..2000\n", rate_hz);
        return 2;
    }
    signal(SIGPIPE, SIG_IGN);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);

    if (posix_storage_open(params_file) != 0) {
        return 2;
    }
    app_init(&g_app, (uint32_t)rate_hz);
    app_enable_sim_faults(&g_app); /* the plant is the rig's: it stages INJECT_FAILURE */
    if (params_file != NULL) {
        /* without --params storage lives in memory for this run only: nothing
         * to load, and no fault to report for it */
        (void)app_load_params(&g_app);
    }
    if (signing_hex != NULL) {
        uint8_t key[32];
        if (parse_key(signing_hex, key) != 0) {
            fprintf(stderr, "pivot-sitl: error: --signing-key: expected 64 hex digits (32 bytes)\n");
            return 2;
        }
        app_set_signing_key(&g_app, key);
    }

    uint16_t mav_bound = 0;
    uint16_t can_bound = 0;
    const int mav_lfd = listen_on("mavlink", (uint16_t)mav_port, &mav_bound);
    if (mav_lfd < 0) {
        return 3;
    }
    const int can_lfd = listen_on("can", can_port, &can_bound);
    if (can_lfd < 0) {
        return 3;
    }
    for (unsigned c = 0; c < APP_MAV_CHANNELS; c++) {
        g_mav[c].fd = -1;
    }
    pcf_decoder_init(&g_pcf);
    /* --mlock (the rig's real-time runs): no page fault in a step. Refused is not an
     * error: the port says so and runs unlocked (the rig reads VmLck back). */
    if (lock_memory && mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
        fprintf(stderr, "pivot-sitl: mlockall refused: %s\n", strerror(errno));
    }
    printf("pivot-sitl: mavlink tcp:127.0.0.1:%u\n", mav_bound);
    printf("pivot-sitl: can tcp:127.0.0.1:%u\n", can_bound);
    printf("pivot-sitl: %s at %ld Hz, %s\n", g_lockstep ? "lockstep" : "realtime", rate_hz,
           FIRMWARE_VERSION_STR);
    printf("pivot-sitl: ready\n");
    fflush(stdout);

    const uint64_t t0 = mono_us();

    while (!g_stop) {
        struct pollfd pfd[2 + APP_MAV_CHANNELS];
        int n = 0;
        pfd[n++] = (struct pollfd){mav_lfd, POLLIN, 0};
        pfd[n++] = (struct pollfd){can_lfd, POLLIN, 0};
        int can_idx = (g_can_fd >= 0) ? n : -1;
        if (g_can_fd >= 0) {
            /* in lockstep with a tick waiting, only MAVLink may be read */
            const bool hold_can = g_lockstep && app_tick_pending(&g_app);
            pfd[n++] = (struct pollfd){g_can_fd, (short)(hold_can ? 0 : POLLIN), 0};
        }
        int mav_idx[APP_MAV_CHANNELS];
        for (unsigned c = 0; c < APP_MAV_CHANNELS; c++) {
            mav_idx[c] = -1;
            if (g_mav[c].fd >= 0) {
                mav_idx[c] = n;
                pfd[n++] = (struct pollfd){g_mav[c].fd, POLLIN, 0};
            }
        }
        int timeout_ms = -1;
        if (!g_lockstep) {
            const uint64_t wait_us = app_realtime_wait_us(&g_app, mono_us() - t0);
            timeout_ms = (int)((wait_us + 999u) / 1000u);
        }
        const int pr = poll(pfd, (nfds_t)n, timeout_ms);
        if (pr < 0 && errno != EINTR) {
            fprintf(stderr, "pivot-sitl: error: poll: %s\n", strerror(errno));
            return 4;
        }
        if (!g_lockstep) {
            app_set_time(&g_app, mono_us() - t0);
        }
        if (pr > 0) {
            if (pfd[0].revents & POLLIN) {
                const int fd = accept_client(mav_lfd);
                unsigned c = 0;
                while (c < APP_MAV_CHANNELS && g_mav[c].fd >= 0) {
                    c++;
                }
                if (fd >= 0 && c < APP_MAV_CHANNELS) {
                    g_mav[c].fd = fd;
                    app_mavlink_channel_reset(&g_app, (uint8_t)c);
                } else if (fd >= 0) {
                    close(fd);
                }
            }
            if (pfd[1].revents & POLLIN) {
                const int fd = accept_client(can_lfd);
                if (fd >= 0 && !g_lockstep) {
                    /* a bus holds no backlog: frames a slow peer cannot take
                     * are dropped (and counted) within ~CAN_RT_SNDBUF bytes,
                     * not queued for seconds in an autotuned socket buffer */
                    const int sndbuf = CAN_RT_SNDBUF;
                    (void)setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
                }
                if (fd >= 0) {
                    close_fd(&g_can_fd);
                    g_can_fd = fd;
                    /* the revents polled were the old connection's (it may have
                     * hung up, and the new one can have its fd number): a recv
                     * on them would block on the new one */
                    can_idx = -1;
                    g_can_rx_len = g_can_rx_pos = 0;
                    pcf_decoder_init(&g_pcf);
                }
            }
            for (unsigned c = 0; c < APP_MAV_CHANNELS; c++) {
                if (mav_idx[c] >= 0 && (pfd[mav_idx[c]].revents & (POLLIN | POLLHUP | POLLERR))) {
                    uint8_t buf[4096];
                    const ssize_t r = recv(g_mav[c].fd, buf, sizeof buf, 0);
                    if (r <= 0) {
                        close_fd(&g_mav[c].fd);
                        continue;
                    }
                    for (ssize_t i = 0; i < r; i++) {
                        app_on_mavlink_byte(&g_app, (uint8_t)c, buf[i]);
                    }
                }
            }
            if (can_idx >= 0 && g_can_fd >= 0 && g_can_rx_pos >= g_can_rx_len &&
                (pfd[can_idx].revents & (POLLIN | POLLHUP | POLLERR))) {
                const ssize_t r = recv(g_can_fd, g_can_rx, sizeof g_can_rx, 0);
                if (r <= 0) {
                    close_fd(&g_can_fd);
                } else {
                    g_can_rx_len = (size_t)r;
                    g_can_rx_pos = 0;
                }
            }
        }
        if (g_lockstep) {
            feed_can();
            while (app_tick_ready(&g_app)) {
                app_step(&g_app, app_tick_time_us(&g_app));
                flush_tx();
                feed_can();
            }
        } else {
            feed_can();
            const uint64_t now = mono_us() - t0;
            if (app_realtime_due(&g_app, now)) {
                app_step(&g_app, now);
            }
        }
        flush_tx();
    }
    flush_tx();
    return 0;
}

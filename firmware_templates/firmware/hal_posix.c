/*
 * hal_posix.c - POSIX HAL for SITL. One datagram socket to the bus peer:
 *   udp       : UDP on 127.0.0.1; for CAN each datagram is SocketCAN's own struct can_frame
 *               (16 bytes) or struct canfd_frame (72 bytes), so the codec is the one AF_CAN uses.
 *   socketcan : AF_CAN/CAN_RAW on a real or vcan interface (Linux), CAN FD frames enabled.
 * Traffic never leaves loopback. SIGTERM/SIGINT make hal_recv return -1 so the loop ends cleanly.
 */
#define _POSIX_C_SOURCE 200809L
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#ifdef __linux__
#include <net/if.h>
#include <sys/ioctl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#endif
#include "hal.h"
#include "hal_posix.h"

static int s_fd = -1;
static struct sockaddr_in s_peer;
static int s_have_peer;
static int s_fixed_peer;
static int s_socketcan;
static int s_gcs_fd = -1;
static struct sockaddr_in s_gcs;
static volatile sig_atomic_t s_stop;

static void on_signal(int sig)
{
    (void)sig;
    s_stop = 1;
}

static int udp_socket(uint16_t local_port, uint16_t *bound)
{
    struct sockaddr_in a;
    socklen_t len = sizeof a;
    int fd = socket(AF_INET, SOCK_DGRAM, 0);
    if (fd < 0) {
        return -1;
    }
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(local_port);
    if (bind(fd, (struct sockaddr *)&a, sizeof a) != 0) {
        close(fd);
        return -1;
    }
    if (getsockname(fd, (struct sockaddr *)&a, &len) == 0 && bound) {
        *bound = ntohs(a.sin_port);
    }
    return fd;
}

static void loopback(struct sockaddr_in *a, uint16_t port)
{
    memset(a, 0, sizeof *a);
    a->sin_family = AF_INET;
    a->sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a->sin_port = htons(port);
}

int hal_posix_open(const hal_posix_config_t *cfg)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    if (cfg->socketcan) {
#ifdef __linux__
        struct sockaddr_can addr;
        struct ifreq ifr;
        int on = 1;
        s_socketcan = 1;
        s_fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
        if (s_fd < 0) {
            perror("socket(PF_CAN)");
            return -1;
        }
        setsockopt(s_fd, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on);
        memset(&ifr, 0, sizeof ifr);
        strncpy(ifr.ifr_name, cfg->channel, IFNAMSIZ - 1);
        if (ioctl(s_fd, SIOCGIFINDEX, &ifr) < 0) {
            perror("SIOCGIFINDEX");
            return -1;
        }
        memset(&addr, 0, sizeof addr);
        addr.can_family = AF_CAN;
        addr.can_ifindex = ifr.ifr_ifindex;
        if (bind(s_fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
            perror("bind(AF_CAN)");
            return -1;
        }
        printf("READY socketcan %s\n", cfg->channel);
#else
        fprintf(stderr, "socketcan needs Linux\n");
        return -1;
#endif
    } else {
        uint16_t bound = 0;
        s_fd = udp_socket(cfg->local_port, &bound);
        if (s_fd < 0) {
            perror("bind(udp)");
            return -1;
        }
        if (cfg->remote_port) {
            loopback(&s_peer, cfg->remote_port);
            s_have_peer = 1;
            s_fixed_peer = 1;
        }
        printf("READY udp %u\n", (unsigned)bound);
    }
    if (cfg->gcs_port) {
        s_gcs_fd = socket(AF_INET, SOCK_DGRAM, 0);
        loopback(&s_gcs, cfg->gcs_port);
    }
    fflush(stdout);
    return 0;
}

int hal_recv(uint8_t *buf, size_t cap, int timeout_ms)
{
    struct pollfd p;
    ssize_t n;
    if (s_stop) {
        return -1;
    }
    p.fd = s_fd;
    p.events = POLLIN;
    p.revents = 0;
    if (poll(&p, 1, timeout_ms) <= 0) {
        return s_stop ? -1 : 0;
    }
    if (s_socketcan) {
        n = recv(s_fd, buf, cap, 0);
    } else {
        struct sockaddr_in from;
        socklen_t len = sizeof from;
        n = recvfrom(s_fd, buf, cap, 0, (struct sockaddr *)&from, &len);
        if (n >= 0 && !s_fixed_peer) {
            s_peer = from; /* no fixed peer: answer whoever spoke last */
            s_have_peer = 1;
        }
    }
    if (n < 0) {
        return s_stop ? -1 : 0;
    }
    return (int)n;
}

int hal_send(const uint8_t *buf, size_t len)
{
    ssize_t n;
    if (s_socketcan) {
        n = write(s_fd, buf, len);
    } else {
        if (!s_have_peer) {
            return -1;
        }
        n = sendto(s_fd, buf, len, 0, (struct sockaddr *)&s_peer, sizeof s_peer);
    }
    return n == (ssize_t)len ? 0 : -1;
}

void hal_send_gcs(const uint8_t *buf, size_t len)
{
    if (s_gcs_fd >= 0) {
        (void)sendto(s_gcs_fd, buf, len, 0, (struct sockaddr *)&s_gcs, sizeof s_gcs);
    }
}

uint32_t hal_millis(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * 1000u + (uint64_t)ts.tv_nsec / 1000000u);
}

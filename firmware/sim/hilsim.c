/*
 * hilsim - run a firmware ELF on an emulated ATmega328P (libsimavr) at wall-clock speed,
 * with its UART0 behind a fresh pseudo-terminal.
 *
 *   hilsim [--link PATH] [--mcu NAME] [--freq HZ] [--tick-us US] [--trace FILE]
 *          [--die-with-parent] FIRMWARE.elf
 *
 * Prints one line "hilsim: pty /dev/pts/N" on stdout once the board runs (and, with
 * --link, makes PATH a symlink to it, removed at exit). Every instance opens its own
 * pty, so several can run at once; nothing shared such as /tmp/simavr-uart0 is made.
 * SIGINT/SIGTERM stop it cleanly (exit 0, link removed); it prints simulated vs wall
 * time on stderr at exit. --trace FILE logs every UART byte with the simulated cycle
 * it crossed: "u CYCLE BYTE" when a host byte enters the UART's receiver, "d CYCLE BYTE"
 * when the firmware sends one (the byte-timing test reads it: simulated cycles are
 * deterministic, wall-clock times on a loaded VM are not).
 *
 * Single-threaded, instead of simavr's uart_pty part (whose stop hangs and which makes
 * a fixed /tmp link): a cycle timer every tick_us of simulated time (1) paces the
 * simulation to the wall clock (sleeping in ppoll on the pty), (2) moves host bytes
 * into the UART while it signals XON, (3) flushes board bytes to the pty. The UART's
 * output IRQ queues board bytes. AVR_UART_FLAG_POLL_SLEEP is cleared (it would sleep
 * on every idle UCSR0A read). simavr's own sleep callback is replaced: pacing is done
 * here, so a sleeping firmware costs almost no host CPU and a busy one runs no faster
 * than the real chip.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "sim_cycle_timers.h"

/* Simulated time between pacing/pty services, us (--tick-us). Smaller: host bytes reach
 * the UART sooner, more host CPU (measured: 100 us ~11 % of a core idle, 250 us ~5 %). */
static unsigned tick_us = 250;

static volatile sig_atomic_t stop_requested;
static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

static avr_t *avr;
static int master = -1, slave = -1;
static avr_irq_t *uart_in;
static int xon;
static avr_cycle_count_t tick_cycles;
static struct timespec t0;

/* host -> board */
static uint8_t in_buf[4096];
static size_t in_head, in_len;
/* board -> host */
static uint8_t out_buf[8192];
static size_t out_len;
static unsigned long long bytes_up, bytes_down, out_dropped;
static FILE *trace;

static void flush_out(void)
{
    while (out_len > 0) {
        ssize_t n = write(master, out_buf, out_len);
        if (n <= 0)
            return; /* EAGAIN: pty full; retry next tick */
        memmove(out_buf, out_buf + n, out_len - (size_t)n);
        out_len -= (size_t)n;
    }
}

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    bytes_down++;
    if (trace)
        fprintf(trace, "d %llu %u\n", (unsigned long long)avr->cycle, value & 0xFF);
    if (out_len < sizeof out_buf)
        out_buf[out_len++] = (uint8_t)value;
    else
        out_dropped++;
    flush_out();
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    xon = 1;
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    xon = 0;
}

static void read_host(void)
{
    if (in_len == 0)
        in_head = 0;
    if (in_head > 0 && in_head + in_len == sizeof in_buf) {
        memmove(in_buf, in_buf + in_head, in_len);
        in_head = 0;
    }
    size_t room = sizeof in_buf - in_head - in_len;
    if (room == 0)
        return;
    ssize_t n = read(master, in_buf + in_head + in_len, room);
    if (n > 0)
        in_len += (size_t)n;
}

static void feed_uart(void)
{
    while (xon && in_len > 0) {
        uint8_t b = in_buf[in_head++];
        in_len--;
        bytes_up++;
        if (trace)
            fprintf(trace, "u %llu %u\n", (unsigned long long)avr->cycle, b);
        avr_raise_irq(uart_in, b); /* may signal XOFF synchronously */
    }
}

static int64_t ns_since_start(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)(t.tv_sec - t0.tv_sec) * 1000000000LL + (t.tv_nsec - t0.tv_nsec);
}

/* Every tick_us simulated: wait until the wall clock has caught up, serving the pty. */
static avr_cycle_count_t on_tick(struct avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)param;
    int64_t sim_ns = (int64_t)((double)when * 1e9 / (double)a->frequency);
    for (;;) {
        read_host();
        feed_uart();
        flush_out();
        int64_t ahead = sim_ns - ns_since_start();
        if (ahead <= 0 || stop_requested)
            break;
        struct pollfd p = {master, POLLIN, 0};
        struct timespec ts = {ahead / 1000000000LL, ahead % 1000000000LL};
        int r = ppoll(&p, 1, &ts, NULL);
        if (r <= 0)
            break; /* timeout (caught up), or a signal */
        if (!(p.revents & POLLIN))
            break; /* hangup etc.: keep time, nothing to read */
    }
    return when + tick_cycles;
}

static void no_sleep(struct avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long; /* pacing happens in on_tick */
}

static void usage(void)
{
    fprintf(stderr, "usage: hilsim [--link PATH] [--mcu NAME] [--freq HZ] [--tick-us US] [--trace FILE] "
                    "[--die-with-parent] FIRMWARE.elf\n");
}

int main(int argc, char **argv)
{
    const char *link_path = NULL, *mcu = "atmega328p", *elf = NULL;
    uint32_t freq = 16000000;
    int die_with_parent = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--link") && i + 1 < argc)
            link_path = argv[++i];
        else if (!strcmp(argv[i], "--mcu") && i + 1 < argc)
            mcu = argv[++i];
        else if (!strcmp(argv[i], "--freq") && i + 1 < argc)
            freq = (uint32_t)strtoul(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--tick-us") && i + 1 < argc)
            tick_us = (unsigned)strtoul(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--trace") && i + 1 < argc) {
            trace = fopen(argv[++i], "w");
            if (!trace) {
                fprintf(stderr, "hilsim: cannot write %s: %s\n", argv[i], strerror(errno));
                return 1;
            }
            setvbuf(trace, NULL, _IOLBF, 0);
        } else if (!strcmp(argv[i], "--die-with-parent"))
            die_with_parent = 1;
        else if (argv[i][0] == '-') {
            usage();
            return 2;
        } else
            elf = argv[i];
    }
    if (!elf || freq == 0 || tick_us == 0 || tick_us > 10000) {
        usage();
        return 2;
    }
    if (die_with_parent) {
        pid_t parent = getppid();
        prctl(PR_SET_PDEATHSIG, SIGTERM);
        if (getppid() != parent)
            return 0; /* the parent is already gone */
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal; /* no SA_RESTART: ppoll returns EINTR */
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    static union {
        elf_firmware_t f;
        char room[64 * 1024]; /* the library may know more fields than its header */
    } fw;
    memset(&fw, 0, sizeof fw);
    struct stat st;
    if (stat(elf, &st) != 0) {
        fprintf(stderr, "hilsim: cannot read firmware %s: %s\n", elf, strerror(errno));
        return 1;
    }
    if (elf_read_firmware(elf, &fw.f) != 0) {
        fprintf(stderr, "hilsim: %s is not a loadable AVR ELF\n", elf);
        return 1;
    }
    if (!fw.f.mmcu[0])
        snprintf(fw.f.mmcu, sizeof fw.f.mmcu, "%s", mcu);
    if (!fw.f.frequency)
        fw.f.frequency = freq;
    avr = avr_make_mcu_by_name(fw.f.mmcu);
    if (!avr) {
        fprintf(stderr, "hilsim: unknown mcu %s\n", fw.f.mmcu);
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw.f);
    avr->frequency = fw.f.frequency;
    avr->sleep = no_sleep;

    /* the pty: raw, non-blocking master; keep our own slave fd open so the master
     * never sees a hangup while no host is connected */
    char name[128];
    struct termios tio;
    if (openpty(&master, &slave, name, NULL, NULL) != 0) {
        fprintf(stderr, "hilsim: openpty: %s\n", strerror(errno));
        return 1;
    }
    tcgetattr(slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(slave, TCSANOW, &tio);
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_xoff, NULL);

    tick_cycles = (avr_cycle_count_t)((uint64_t)avr->frequency * tick_us / 1000000ULL);
    if (tick_cycles == 0)
        tick_cycles = 1;
    avr_cycle_timer_register(avr, tick_cycles, on_tick, NULL);

    if (link_path) {
        struct stat ls;
        if (lstat(link_path, &ls) == 0 && S_ISLNK(ls.st_mode))
            unlink(link_path); /* a stale link of an earlier run */
        if (symlink(name, link_path) != 0) {
            fprintf(stderr, "hilsim: cannot link %s -> %s: %s\n", link_path, name,
                    strerror(errno));
            return 1;
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t0);
    printf("hilsim: pty %s\n", name);
    fflush(stdout);

    int state = cpu_Running;
    while (!stop_requested) {
        state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed)
            break;
    }
    double wall_s = (double)ns_since_start() / 1e9;
    double sim_s = (double)avr->cycle / (double)avr->frequency;
    fprintf(stderr,
            "hilsim: stopped (%s): simulated %.3f s in %.3f s wall (ratio %.3f), %llu bytes "
            "host->board, %llu board->host, %llu dropped\n",
            stop_requested ? "signal" : (state == cpu_Crashed ? "crashed" : "done"), sim_s,
            wall_s, wall_s > 0 ? sim_s / wall_s : 0.0, bytes_up, bytes_down, out_dropped);
    if (link_path)
        unlink(link_path);
    if (trace)
        fclose(trace);
    close(master);
    close(slave);
    avr_terminate(avr);
    return state == cpu_Crashed ? 1 : 0;
}

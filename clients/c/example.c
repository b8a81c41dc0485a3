/* example.c: print the orientation stream of the arcball-hid daemon, reconnecting when it restarts.
 *
 *   cc -std=c99 -Wall -o abh-example example.c && ./abh-example [options]
 *
 *   --device NAME     only this device (default: all)
 *   --rate HZ         at most HZ messages per second per device (default: every one)
 *   --count N         stop after N stream messages (default: run until killed)
 *   --get             print one "get" reply and exit
 *   --set W X Y Z     set the orientation, print the reply and exit
 *   --reconnect       when the daemon goes away, connect again (with a pause) and subscribe again
 *
 * Output: one line per orientation, "DEVICE SEQ T W X Y Z DRAGGING"; "connected" and
 * "disconnected" lines when the connection changes.  The socket is found as the daemon
 * finds it ($ARCBALL_HID_SOCKET, $XDG_RUNTIME_DIR/arcball-hid.sock, ...).
 */
#define _POSIX_C_SOURCE 200809L
#define ARCBALL_HID_IMPLEMENTATION
#include "arcball_hid.h"

#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static void print_orientation(const abh_orientation *o)
{
    printf("%s %llu %.6f %.17g %.17g %.17g %.17g %d\n", o->device, o->seq, o->t,
           o->q[0], o->q[1], o->q[2], o->q[3], o->dragging);
}

static void pause_ms(long ms)
{
    struct timespec ts;
    ts.tv_sec = ms / 1000;
    ts.tv_nsec = (ms % 1000) * 1000000L;
    nanosleep(&ts, NULL);
}

int main(int argc, char **argv)
{
    const char *device = NULL;
    double rate = 0.0, q[4];
    long count = -1, seen = 0;
    int do_get = 0, do_set = 0, reconnect = 0, i;
    abh_client c;
    abh_orientation o;

    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--device") == 0 && i + 1 < argc) device = argv[++i];
        else if (strcmp(argv[i], "--rate") == 0 && i + 1 < argc) rate = atof(argv[++i]);
        else if (strcmp(argv[i], "--count") == 0 && i + 1 < argc) count = atol(argv[++i]);
        else if (strcmp(argv[i], "--get") == 0) do_get = 1;
        else if (strcmp(argv[i], "--reconnect") == 0) reconnect = 1;
        else if (strcmp(argv[i], "--set") == 0 && i + 4 < argc) {
            int k;
            for (k = 0; k < 4; k++) q[k] = atof(argv[++i]);
            do_set = 1;
        } else {
            fprintf(stderr, "usage: %s [--device NAME] [--rate HZ] [--count N] [--get] [--set W X Y Z] [--reconnect]\n",
                    argv[0]);
            return 2;
        }
    }
    setvbuf(stdout, NULL, _IOLBF, 0);

    for (;;) {
        if (abh_connect(&c, NULL, 2000) != 0) {
            if (!reconnect) {
                fprintf(stderr, "arcball-hid: %s\n", c.error);
                return 1;
            }
            pause_ms(100); /* the daemon is restarting: try again shortly */
            continue;
        }
        printf("connected\n");
        if (do_get || do_set) {
            int r = do_set ? abh_set(&c, device, q, &o, 2000) : abh_get(&c, device, &o, 2000);
            if (r != 0) {
                fprintf(stderr, "arcball-hid: %s\n", c.error);
                abh_close(&c);
                return 1;
            }
            print_orientation(&o);
            abh_close(&c);
            return 0;
        }
        if (abh_subscribe(&c, device ? &device : NULL, device ? 1 : 0, rate) != 0) {
            fprintf(stderr, "arcball-hid: %s\n", c.error);
            abh_close(&c);
            if (!reconnect) return 1;
            continue;
        }
        for (;;) {
            int r = abh_read(&c, &o);
            if (r == 1) {
                print_orientation(&o);
                if (count >= 0 && ++seen >= count) {
                    abh_close(&c);
                    return 0;
                }
            } else if (r < 0) {
                break;
            } else {
                /* Nothing now: a real program would do its frame's work here; we wait on the fd. */
                struct pollfd p;
                p.fd = abh_fd(&c);
                p.events = POLLIN;
                p.revents = 0;
                poll(&p, 1, 1000);
            }
        }
        printf("disconnected\n");
        abh_close(&c);
        if (!reconnect) return 1;
    }
}

/* The C client's parser and line splitter on a corpus file, for tests/clients/test_c_client.py.
 *
 *   abh_fuzz FILE SEED
 *
 * Each '\n'-separated line of FILE (any bytes, NULs included) goes through
 * abh_parse_line, and one result line is printed per input line:
 *   X                                   not a message (-1)
 *   H PROTOCOL | K ID | E CODE ID | U   hello, ok, error, other type
 *   O DEVICE_HEX SEQ T W X Y Z DRAGGING HAS_ID   an orientation (%.17g)
 * Then the whole file is fed to a client in chunks of pseudo-random sizes
 * (SEED), and "F queued bad skipped dropped" is printed: every line must count
 * exactly once, however the bytes were cut.
 */
#define _POSIX_C_SOURCE 200809L
#define ARCBALL_HID_IMPLEMENTATION
#include "arcball_hid.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void hex(const char *s)
{
    if (!*s) { printf("-"); return; }
    for (; *s; s++) printf("%02x", (unsigned char)*s);
}

int main(int argc, char **argv)
{
    FILE *f;
    char *data;
    long size;
    size_t pos = 0, start;
    unsigned long seed, queued = 0;
    abh_client *c;
    abh_orientation o;

    if (argc != 3 || !(f = fopen(argv[1], "rb"))) return 2;
    seed = strtoul(argv[2], NULL, 10);
    fseek(f, 0, SEEK_END);
    size = ftell(f);
    fseek(f, 0, SEEK_SET);
    data = malloc((size_t)size + 1);
    if (!data || fread(data, 1, (size_t)size, f) != (size_t)size) return 2;
    fclose(f);

    for (start = 0; start < (size_t)size; start = pos + 1) {
        abh_message m;
        const char *nl = memchr(data + start, '\n', (size_t)size - start);
        pos = nl ? (size_t)(nl - data) : (size_t)size;
        if (abh_parse_line(data + start, pos - start, &m) != 0) { printf("X\n"); continue; }
        switch (m.type) {
        case ABH_MSG_HELLO: printf("H %d\n", m.protocol); break;
        case ABH_MSG_OK: printf("K %lld\n", m.has_id ? m.id : -1); break;
        case ABH_MSG_ERROR: printf("E %s %lld\n", m.error[0] ? m.error : "-", m.has_id ? m.id : -1); break;
        case ABH_MSG_ORIENTATION:
            printf("O ");
            hex(m.o.device);
            printf(" %llu %.17g %.17g %.17g %.17g %.17g %d %d\n", m.o.seq, m.o.t, m.o.q[0], m.o.q[1], m.o.q[2],
                   m.o.q[3], m.o.dragging, m.has_id);
            break;
        default: printf("U\n");
        }
    }

    c = malloc(sizeof *c); /* the client struct holds its line buffer: keep it off the stack */
    if (!c) return 2;
    abh_init(c);
    for (pos = 0; pos < (size_t)size;) {
        size_t n;
        seed = seed * 1103515245UL + 12345UL;
        n = 1 + (seed >> 8) % 300;
        if (n > (size_t)size - pos) n = (size_t)size - pos;
        abh_feed(c, data + pos, n);
        pos += n;
        while (abh_read(c, &o) == 1) queued++;
    }
    abh_feed(c, "\n", 1); /* end the last line, as the end of a connection would not: counted too */
    while (abh_read(c, &o) == 1) queued++;
    printf("F %lu %lu %lu %lu\n", queued, c->bad_lines, c->skipped_lines, c->dropped);
    free(c);
    free(data);
    return 0;
}

/* arcball_hid.h: a C client for the arcball-hid daemon's socket (docs/protocol.md).
 *
 * One header, C99, POSIX libc only (no libm, no JSON library).  In exactly one
 * source file of your program:
 *
 *     #define ARCBALL_HID_IMPLEMENTATION
 *     #include "arcball_hid.h"
 *
 * and include it without the define anywhere else.  Usage (see example.c):
 *
 *     abh_client c;
 *     abh_orientation o;
 *     if (abh_connect(&c, NULL, 2000) != 0) { ... c.error says why ... }
 *     abh_subscribe(&c, NULL, 0, 60.0);          // all devices, at most 60 Hz each
 *     for (;;) {                                 // e.g. once per frame of your loop
 *         int r = abh_read(&c, &o);              // never blocks
 *         if (r == 1) use(o.device, o.q);        // q = w x y z, view frame
 *         else if (r < 0) break;                 // daemon gone: abh_close, abh_connect again
 *         else wait_for(abh_fd(&c));             // 0: nothing now (poll/select the fd)
 *     }
 *     abh_get(&c, "ball", &o, 1000);             // one orientation (the reply to "get")
 *     double q[4] = {1, 0, 0, 0};
 *     abh_set(&c, "ball", q, &o, 1000);          // set it; o is the new one
 *     abh_close(&c);
 *
 * Rules of this header:
 *  - The socket path is found exactly as the daemon finds it
 *    (arcball_hid/paths.py): $ARCBALL_HID_SOCKET if set and not empty, else
 *    $XDG_RUNTIME_DIR/arcball-hid.sock, else <tmp>/arcball-hid-<uid>/arcball-hid.sock
 *    where <tmp> is Python's tempfile.gettempdir(): the first of $TMPDIR, $TEMP,
 *    $TMP, /tmp, /var/tmp, /usr/tmp that is a writable directory.
 *  - Reading never blocks and never overflows: a line longer than
 *    ABH_LINE_MAX is skipped whole (counted in skipped_lines), a line that is
 *    not a message this client understands is ignored (counted in bad_lines),
 *    unknown keys and types are ignored, as the protocol asks of clients.
 *  - Numbers are read and written with '.' whatever the C locale says.
 *  - Stream messages that arrive while abh_get/abh_set wait for their reply
 *    are kept (the newest ABH_QUEUE of them) and returned by abh_read first.
 *  - Nothing here calls exit or prints; errors are return values, and
 *    c->error holds a short reason.
 */
#ifndef ARCBALL_HID_H
#define ARCBALL_HID_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define ABH_NAME_MAX 128    /* longest device name kept, with its NUL (longer: the message is skipped) */
#define ABH_LINE_MAX 16384  /* longest line parsed (a status reply can be long; it is skipped) */
#define ABH_QUEUE 64        /* stream messages kept while a command waits for its reply */
#define ABH_PATH_MAX 108    /* sizeof(sockaddr_un.sun_path) on Linux */

enum abh_type {
    ABH_MSG_NONE = 0,
    ABH_MSG_HELLO,
    ABH_MSG_ORIENTATION,
    ABH_MSG_OK,
    ABH_MSG_ERROR,
    ABH_MSG_OTHER       /* a JSON object of a type this client does not use (status, ...) */
};

typedef struct abh_orientation {
    char device[ABH_NAME_MAX];
    unsigned long long seq;
    double t;           /* device time, seconds */
    double q[4];        /* w, x, y, z: unit, view frame (x right, y up, z toward the viewer) */
    int dragging;
} abh_orientation;

typedef struct abh_message {
    int type;           /* enum abh_type */
    int has_id;
    long long id;       /* only integer ids are read (this client sends those) */
    int protocol;       /* hello */
    char error[32];     /* error: the code, e.g. "unknown_device" */
    abh_orientation o;  /* orientation */
} abh_message;

typedef struct abh_client {
    int fd;
    int protocol;                       /* from the hello; 0 before it */
    char error[96];                     /* why the last call failed */
    unsigned long skipped_lines, bad_lines, dropped;
    /* internal */
    char buf[ABH_LINE_MAX];
    size_t len;
    int discarding;                     /* inside a line longer than the buffer */
    long long next_id, wait_id;
    int got_reply;
    abh_message reply;
    abh_orientation queue[ABH_QUEUE];
    size_t q_head, q_len;
} abh_client;

int abh_socket_path(char *out, size_t size);
int abh_connect(abh_client *c, const char *path, int timeout_ms);
int abh_fd(const abh_client *c);
int abh_subscribe(abh_client *c, const char *const *devices, size_t ndevices, double rate);
int abh_read(abh_client *c, abh_orientation *out);
int abh_get(abh_client *c, const char *device, abh_orientation *out, int timeout_ms);
int abh_set(abh_client *c, const char *device, const double q[4], abh_orientation *out, int timeout_ms);
void abh_close(abh_client *c);
/* The parser and the line splitter, on their own (no socket), for tests and other transports: */
int abh_parse_line(const char *line, size_t len, abh_message *msg);
void abh_init(abh_client *c);
void abh_feed(abh_client *c, const char *data, size_t n);

#ifdef __cplusplus
}
#endif
#endif /* ARCBALL_HID_H */

/* ------------------------------------------------------------------------- */
#ifdef ARCBALL_HID_IMPLEMENTATION

#ifndef _POSIX_C_SOURCE
#error "define _POSIX_C_SOURCE 200809L (or _DEFAULT_SOURCE) before including arcball_hid.h with ARCBALL_HID_IMPLEMENTATION"
#endif

#include <errno.h>
#include <fcntl.h>
#include <locale.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

static void abh__seterr(abh_client *c, const char *what)
{
    snprintf(c->error, sizeof c->error, "%s", what);
}

/* ---- socket path (arcball_hid/paths.py) ---- */

static int abh__writable_dir(const char *p)
{
    struct stat st;
    return p && *p && stat(p, &st) == 0 && S_ISDIR(st.st_mode) && access(p, W_OK | X_OK) == 0;
}

int abh_socket_path(char *out, size_t size)
{
    const char *explicit_path = getenv("ARCBALL_HID_SOCKET");
    const char *runtime = getenv("XDG_RUNTIME_DIR");
    const char *candidates[6];
    const char *tmp = "/tmp";
    int n, i;

    if (explicit_path && *explicit_path) {
        n = snprintf(out, size, "%s", explicit_path);
    } else if (runtime && *runtime) {
        n = snprintf(out, size, "%s/arcball-hid.sock", runtime);
    } else {
        candidates[0] = getenv("TMPDIR");
        candidates[1] = getenv("TEMP");
        candidates[2] = getenv("TMP");
        candidates[3] = "/tmp";
        candidates[4] = "/var/tmp";
        candidates[5] = "/usr/tmp";
        for (i = 0; i < 6; i++) {
            if (abh__writable_dir(candidates[i])) {
                tmp = candidates[i];
                break;
            }
        }
        n = snprintf(out, size, "%s/arcball-hid-%lu/arcball-hid.sock", tmp, (unsigned long)getuid());
    }
    return (n < 0 || (size_t)n >= size) ? -1 : 0;
}

/* ---- the JSON subset: one object per line ---- */

typedef struct {
    const char *p, *end;
} abh__cur;

static void abh__ws(abh__cur *s)
{
    while (s->p < s->end && (*s->p == ' ' || *s->p == '\t' || *s->p == '\r' || *s->p == '\n'))
        s->p++;
}

static int abh__lit(abh__cur *s, const char *word)
{
    size_t n = strlen(word);
    if ((size_t)(s->end - s->p) < n || memcmp(s->p, word, n) != 0)
        return -1;
    s->p += n;
    return 0;
}

static int abh__hex4(const char *p, unsigned *v)
{
    int i;
    *v = 0;
    for (i = 0; i < 4; i++) {
        char ch = p[i];
        unsigned d;
        if (ch >= '0' && ch <= '9') d = (unsigned)(ch - '0');
        else if (ch >= 'a' && ch <= 'f') d = (unsigned)(ch - 'a' + 10);
        else if (ch >= 'A' && ch <= 'F') d = (unsigned)(ch - 'A' + 10);
        else return -1;
        *v = *v * 16 + d;
    }
    return 0;
}

/* A string at s->p (the opening quote); decoded UTF-8 into out (size > 0), NUL-terminated.
 * Returns 0, 1 when it was cut at size (out still terminated), -1 when malformed. */
static int abh__string(abh__cur *s, char *out, size_t size)
{
    size_t n = 0;
    int cut = 0;
    if (s->p >= s->end || *s->p != '"')
        return -1;
    s->p++;
    while (s->p < s->end) {
        unsigned char ch = (unsigned char)*s->p++;
        unsigned cp;
        char enc[4];
        size_t k, m;
        if (ch == '"') {
            if (out) out[n] = '\0';
            return cut;
        }
        if (ch < 0x20)
            return -1;
        if (ch != '\\') {
            enc[0] = (char)ch;
            m = 1;
        } else {
            if (s->p >= s->end)
                return -1;
            ch = (unsigned char)*s->p++;
            switch (ch) {
            case '"': case '\\': case '/': enc[0] = (char)ch; m = 1; break;
            case 'b': enc[0] = '\b'; m = 1; break;
            case 'f': enc[0] = '\f'; m = 1; break;
            case 'n': enc[0] = '\n'; m = 1; break;
            case 'r': enc[0] = '\r'; m = 1; break;
            case 't': enc[0] = '\t'; m = 1; break;
            case 'u':
                if (s->end - s->p < 4 || abh__hex4(s->p, &cp) != 0)
                    return -1;
                s->p += 4;
                if (cp == 0 && out)
                    return -1; /* a NUL cannot be in a C string: the message is skipped, not cut short */
                if (cp >= 0xD800 && cp <= 0xDBFF) {
                    unsigned lo;
                    if (s->end - s->p >= 6 && s->p[0] == '\\' && s->p[1] == 'u' && abh__hex4(s->p + 2, &lo) == 0
                            && lo >= 0xDC00 && lo <= 0xDFFF) {
                        s->p += 6;
                        cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
                    } else {
                        cp = 0xFFFD; /* a lone surrogate: Python's json keeps it; we cannot in UTF-8 */
                    }
                } else if (cp >= 0xDC00 && cp <= 0xDFFF) {
                    cp = 0xFFFD;
                }
                if (cp < 0x80) { enc[0] = (char)cp; m = 1; }
                else if (cp < 0x800) { enc[0] = (char)(0xC0 | (cp >> 6)); enc[1] = (char)(0x80 | (cp & 0x3F)); m = 2; }
                else if (cp < 0x10000) {
                    enc[0] = (char)(0xE0 | (cp >> 12)); enc[1] = (char)(0x80 | ((cp >> 6) & 0x3F));
                    enc[2] = (char)(0x80 | (cp & 0x3F)); m = 3;
                } else {
                    enc[0] = (char)(0xF0 | (cp >> 18)); enc[1] = (char)(0x80 | ((cp >> 12) & 0x3F));
                    enc[2] = (char)(0x80 | ((cp >> 6) & 0x3F)); enc[3] = (char)(0x80 | (cp & 0x3F)); m = 4;
                }
                break;
            default:
                return -1;
            }
        }
        for (k = 0; k < m; k++) {
            if (out && n + 1 < size) out[n++] = enc[k];
            else cut = 1;
        }
    }
    return -1;
}

/* A JSON number at s->p: the exact JSON grammar, converted with strtod under any locale. */
static int abh__number(abh__cur *s, double *v, int *is_int)
{
    const char *start = s->p, *q = s->p;
    char tmp[64], *endp;
    const char *dp = localeconv()->decimal_point;
    size_t n, i;

    *is_int = 1;
    if (q < s->end && *q == '-') q++;
    if (q >= s->end) return -1;
    if (*q == '0') q++;
    else if (*q >= '1' && *q <= '9') { while (q < s->end && *q >= '0' && *q <= '9') q++; }
    else return -1;
    if (q < s->end && *q == '.') {
        *is_int = 0;
        q++;
        if (q >= s->end || *q < '0' || *q > '9') return -1;
        while (q < s->end && *q >= '0' && *q <= '9') q++;
    }
    if (q < s->end && (*q == 'e' || *q == 'E')) {
        *is_int = 0;
        q++;
        if (q < s->end && (*q == '+' || *q == '-')) q++;
        if (q >= s->end || *q < '0' || *q > '9') return -1;
        while (q < s->end && *q >= '0' && *q <= '9') q++;
    }
    n = (size_t)(q - start);
    if (n >= sizeof tmp)
        return -1; /* the server writes at most 17 significant digits: longer is not ours */
    memcpy(tmp, start, n);
    tmp[n] = '\0';
    if (dp && dp[0] && dp[0] != '.' && dp[1] == '\0') {
        for (i = 0; i < n; i++)
            if (tmp[i] == '.') tmp[i] = dp[0];
    }
    errno = 0;
    *v = strtod(tmp, &endp);
    if (endp != tmp + n || (errno == ERANGE && (*v > 1.0 || *v < -1.0)))
        return -1; /* beyond the range of a double, as the protocol refuses (an underflow is fine) */
    s->p = q;
    return 0;
}

static int abh__skip(abh__cur *s, int depth);

static int abh__skip_container(abh__cur *s, int depth, char close)
{
    abh__ws(s);
    if (s->p < s->end && *s->p == close) { s->p++; return 0; }
    for (;;) {
        abh__ws(s);
        if (close == '}') {
            if (abh__string(s, NULL, 0) < 0) return -1;
            abh__ws(s);
            if (s->p >= s->end || *s->p++ != ':') return -1;
        }
        if (abh__skip(s, depth + 1) != 0) return -1;
        abh__ws(s);
        if (s->p >= s->end) return -1;
        if (*s->p == ',') { s->p++; continue; }
        if (*s->p == close) { s->p++; return 0; }
        return -1;
    }
}

/* Skip any JSON value (bounded nesting, so a hostile line cannot exhaust the stack). */
static int abh__skip(abh__cur *s, int depth)
{
    double v;
    int is_int;
    abh__ws(s);
    if (s->p >= s->end || depth > 32) return -1;
    switch (*s->p) {
    case '"': return abh__string(s, NULL, 0) < 0 ? -1 : 0;
    case '{': s->p++; return abh__skip_container(s, depth, '}');
    case '[': s->p++; return abh__skip_container(s, depth, ']');
    case 't': return abh__lit(s, "true");
    case 'f': return abh__lit(s, "false");
    case 'n': return abh__lit(s, "null");
    default: return abh__number(s, &v, &is_int);
    }
}

static int abh__finite(double v)
{
    return v == v && v - v == 0.0; /* no NaN, no infinity (without libm's isfinite) */
}

int abh_parse_line(const char *line, size_t len, abh_message *msg)
{
    abh__cur s;
    char key[24], type[24];
    int have_type = 0, have_q = 0, have_seq = 0, have_t = 0, have_device = 0, r, is_int;
    double v;

    s.p = line;
    s.end = line + len;
    memset(msg, 0, sizeof *msg);
    type[0] = '\0';
    abh__ws(&s);
    if (s.p >= s.end || *s.p++ != '{')
        return -1;
    abh__ws(&s);
    if (s.p < s.end && *s.p == '}') {
        s.p++;
    } else {
        for (;;) {
            abh__ws(&s);
            r = abh__string(&s, key, sizeof key);
            if (r < 0) return -1;
            if (r > 0) key[0] = '\0'; /* a long key is none of ours: its value is skipped */
            abh__ws(&s);
            if (s.p >= s.end || *s.p++ != ':') return -1;
            abh__ws(&s);
            if (s.p >= s.end) return -1;
            if (strcmp(key, "type") == 0 && *s.p == '"') {
                if (abh__string(&s, type, sizeof type) != 0) type[0] = '\0';
                have_type = 1;
            } else if (strcmp(key, "device") == 0 && *s.p == '"') {
                r = abh__string(&s, msg->o.device, sizeof msg->o.device);
                if (r < 0) return -1;
                have_device = (r == 0);
            } else if (strcmp(key, "error") == 0 && *s.p == '"') {
                if (abh__string(&s, msg->error, sizeof msg->error) < 0) return -1;
            } else if (strcmp(key, "q") == 0 && *s.p == '[') {
                /* Four numbers, or (in a message type we do not know) anything: then skipped. */
                const char *mark = s.p;
                int i, ok = 1;
                s.p++;
                for (i = 0; i < 4 && ok; i++) {
                    abh__ws(&s);
                    ok = abh__number(&s, &msg->o.q[i], &is_int) == 0;
                    abh__ws(&s);
                    ok = ok && s.p < s.end && *s.p++ == (i < 3 ? ',' : ']');
                }
                if (!ok) {
                    s.p = mark;
                    if (abh__skip(&s, 1) != 0) return -1;
                }
                have_q = ok;
            } else if ((strcmp(key, "seq") == 0 || strcmp(key, "t") == 0 || strcmp(key, "id") == 0
                        || strcmp(key, "protocol") == 0) && (*s.p == '-' || (*s.p >= '0' && *s.p <= '9'))) {
                if (abh__number(&s, &v, &is_int) != 0) return -1;
                if (key[0] == 's') {
                    if (!is_int || v < 0 || v > 9007199254740992.0) return -1;
                    msg->o.seq = (unsigned long long)v;
                    have_seq = 1;
                } else if (key[0] == 't') {
                    msg->o.t = v;
                    have_t = 1;
                } else if (key[0] == 'i') {
                    /* only the integer ids this client sends are matched; others are skipped */
                    if (is_int && v > -9007199254740992.0 && v < 9007199254740992.0) {
                        msg->id = (long long)v;
                        msg->has_id = 1;
                    }
                } else {
                    msg->protocol = (is_int && v >= 0 && v < 1000000) ? (int)v : -1;
                }
            } else if (strcmp(key, "dragging") == 0 && (*s.p == 't' || *s.p == 'f')) {
                msg->o.dragging = *s.p == 't';
                if (abh__lit(&s, msg->o.dragging ? "true" : "false") != 0) return -1;
            } else {
                if (abh__skip(&s, 1) != 0) return -1;
            }
            abh__ws(&s);
            if (s.p >= s.end) return -1;
            if (*s.p == ',') { s.p++; continue; }
            if (*s.p == '}') { s.p++; break; }
            return -1;
        }
    }
    abh__ws(&s);
    if (s.p != s.end || !have_type)
        return -1;
    if (strcmp(type, "orientation") == 0) {
        int i;
        if (!have_q || !have_seq || !have_t || !have_device || !abh__finite(msg->o.t))
            return -1;
        for (i = 0; i < 4; i++)
            if (!abh__finite(msg->o.q[i])) return -1;
        msg->type = ABH_MSG_ORIENTATION;
    } else if (strcmp(type, "hello") == 0) {
        msg->type = ABH_MSG_HELLO;
    } else if (strcmp(type, "ok") == 0) {
        msg->type = ABH_MSG_OK;
    } else if (strcmp(type, "error") == 0) {
        msg->type = ABH_MSG_ERROR;
    } else {
        msg->type = ABH_MSG_OTHER;
    }
    return 0;
}

/* ---- the line splitter and dispatch ---- */

void abh_init(abh_client *c)
{
    memset(c, 0, sizeof *c);
    c->fd = -1;
    c->next_id = 1;
    c->wait_id = -1;
}

static void abh__queue_push(abh_client *c, const abh_orientation *o)
{
    if (c->q_len == ABH_QUEUE) { /* keep the newest: the stream is a state, not a log */
        c->q_head = (c->q_head + 1) % ABH_QUEUE;
        c->q_len--;
        c->dropped++;
    }
    c->queue[(c->q_head + c->q_len) % ABH_QUEUE] = *o;
    c->q_len++;
}

static void abh__dispatch(abh_client *c, const char *line, size_t n)
{
    abh_message m;
    size_t i;
    for (i = 0; i < n && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r'); i++)
        ;
    if (i == n)
        return; /* a blank line */
    if (abh_parse_line(line, n, &m) != 0) {
        c->bad_lines++;
        return;
    }
    if (m.has_id && m.id == c->wait_id && m.type != ABH_MSG_OTHER) {
        c->reply = m;
        c->got_reply = 1;
        c->wait_id = -1;
        return;
    }
    if (m.type == ABH_MSG_HELLO)
        c->protocol = m.protocol;
    else if (m.type == ABH_MSG_ORIENTATION && !m.has_id)
        abh__queue_push(c, &m.o);
}

void abh_feed(abh_client *c, const char *data, size_t n)
{
    while (n > 0) {
        const char *nl = memchr(data, '\n', n);
        size_t take = nl ? (size_t)(nl - data) : n;
        if (c->discarding) {
            if (nl) c->discarding = 0;
        } else if (c->len + take > sizeof c->buf) {
            c->skipped_lines++; /* longer than we parse: drop it to its end */
            c->len = 0;
            c->discarding = nl == NULL;
        } else {
            memcpy(c->buf + c->len, data, take);
            c->len += take;
            if (nl) {
                abh__dispatch(c, c->buf, c->len);
                c->len = 0;
            }
        }
        if (!nl)
            return;
        data = nl + 1;
        n -= take + 1;
    }
}

/* ---- the socket ---- */

static long long abh__now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* Read what is there (0), or wait up to timeout_ms for something (timeout_ms > 0).
 * Returns -1 when the connection closed or failed. */
static int abh__pump(abh_client *c, int timeout_ms)
{
    char chunk[4096];
    for (;;) {
        ssize_t r = recv(c->fd, chunk, sizeof chunk, 0);
        if (r > 0) {
            abh_feed(c, chunk, (size_t)r);
            if ((size_t)r < sizeof chunk)
                return 0;
            continue;
        }
        if (r == 0) {
            abh__seterr(c, "the daemon closed the connection");
            return -1;
        }
        if (errno == EINTR)
            continue;
        if (errno != EAGAIN && errno != EWOULDBLOCK) {
            snprintf(c->error, sizeof c->error, "recv: %s", strerror(errno));
            return -1;
        }
        if (timeout_ms <= 0)
            return 0;
        {
            struct pollfd p;
            int pr;
            p.fd = c->fd;
            p.events = POLLIN;
            p.revents = 0;
            pr = poll(&p, 1, timeout_ms);
            if (pr < 0 && errno != EINTR) {
                snprintf(c->error, sizeof c->error, "poll: %s", strerror(errno));
                return -1;
            }
            if (pr == 0)
                return 0;
            timeout_ms = 0; /* readable now: one more recv, no more waiting */
        }
    }
}

static int abh__send(abh_client *c, const char *text, size_t n)
{
    while (n > 0) {
        ssize_t w = send(c->fd, text, n, MSG_NOSIGNAL);
        if (w > 0) {
            text += w;
            n -= (size_t)w;
        } else if (w < 0 && errno == EINTR) {
            continue;
        } else if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            struct pollfd p;
            p.fd = c->fd;
            p.events = POLLOUT;
            p.revents = 0;
            if (poll(&p, 1, 1000) <= 0) {
                abh__seterr(c, "the daemon does not read (send timed out)");
                return -1;
            }
        } else {
            snprintf(c->error, sizeof c->error, "send: %s", strerror(errno));
            return -1;
        }
    }
    return 0;
}

int abh_connect(abh_client *c, const char *path, int timeout_ms)
{
    struct sockaddr_un addr;
    char found[ABH_PATH_MAX + 64];
    long long deadline;

    abh_init(c);
    if (!path) {
        if (abh_socket_path(found, sizeof found) != 0) {
            abh__seterr(c, "socket path too long");
            return -1;
        }
        path = found;
    }
    if (strlen(path) >= sizeof addr.sun_path) {
        abh__seterr(c, "socket path too long for a Unix socket");
        return -1;
    }
    memset(&addr, 0, sizeof addr);
    addr.sun_family = AF_UNIX;
    memcpy(addr.sun_path, path, strlen(path) + 1);
    c->fd = socket(AF_UNIX, SOCK_STREAM, 0);
    if (c->fd < 0) {
        snprintf(c->error, sizeof c->error, "socket: %s", strerror(errno));
        return -1;
    }
    if (connect(c->fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        snprintf(c->error, sizeof c->error, "connect %.40s: %s", path, strerror(errno));
        close(c->fd);
        c->fd = -1;
        return -1;
    }
    fcntl(c->fd, F_SETFD, FD_CLOEXEC);
    fcntl(c->fd, F_SETFL, fcntl(c->fd, F_GETFL) | O_NONBLOCK);
    deadline = abh__now_ms() + timeout_ms;
    while (c->protocol == 0) {
        long long left = deadline - abh__now_ms();
        if (left <= 0 || abh__pump(c, (int)left) != 0) {
            if (left <= 0) abh__seterr(c, "no hello from the daemon");
            abh_close(c);
            return -1;
        }
    }
    if (c->protocol != 1) {
        snprintf(c->error, sizeof c->error, "protocol %d, expected 1", c->protocol);
        abh_close(c);
        return -1;
    }
    return 0;
}

int abh_fd(const abh_client *c)
{
    return c->fd;
}

/* JSON-escape s into the buffer at *pos (bounded); returns -1 when it does not fit. */
static int abh__put_string(char *out, size_t size, size_t *pos, const char *s)
{
    const unsigned char *u = (const unsigned char *)s;
    if (*pos + 1 >= size) return -1;
    out[(*pos)++] = '"';
    for (; *u; u++) {
        char esc[8];
        size_t m;
        if (*u == '"' || *u == '\\') { esc[0] = '\\'; esc[1] = (char)*u; m = 2; }
        else if (*u < 0x20) { snprintf(esc, sizeof esc, "\\u%04x", *u); m = 6; }
        else { esc[0] = (char)*u; m = 1; }
        if (*pos + m + 1 >= size) return -1;
        memcpy(out + *pos, esc, m);
        *pos += m;
    }
    if (*pos + 1 >= size) return -1;
    out[(*pos)++] = '"';
    out[*pos] = '\0';
    return 0;
}

static int abh__put(char *out, size_t size, size_t *pos, const char *text)
{
    size_t n = strlen(text);
    if (*pos + n + 1 >= size) return -1;
    memcpy(out + *pos, text, n + 1);
    *pos += n;
    return 0;
}

/* A finite double with '.' as the decimal point whatever the locale; -1 for NaN/infinity. */
static int abh__put_number(char *out, size_t size, size_t *pos, double v)
{
    char tmp[40];
    const char *dp = localeconv()->decimal_point;
    size_t i;
    if (!abh__finite(v)) return -1;
    snprintf(tmp, sizeof tmp, "%.17g", v);
    if (dp && dp[0] && dp[0] != '.' && dp[1] == '\0')
        for (i = 0; tmp[i]; i++)
            if (tmp[i] == dp[0]) tmp[i] = '.';
    return abh__put(out, size, pos, tmp);
}

int abh_subscribe(abh_client *c, const char *const *devices, size_t ndevices, double rate)
{
    char line[4096];
    size_t pos = 0, i;
    int bad = 0;
    if (c->fd < 0) { abh__seterr(c, "not connected"); return -1; }
    bad |= abh__put(line, sizeof line, &pos, "{\"cmd\":\"subscribe\"");
    if (ndevices > 0) {
        bad |= abh__put(line, sizeof line, &pos, ",\"devices\":[");
        for (i = 0; i < ndevices; i++) {
            if (i) bad |= abh__put(line, sizeof line, &pos, ",");
            bad |= abh__put_string(line, sizeof line, &pos, devices[i]);
        }
        bad |= abh__put(line, sizeof line, &pos, "]");
    }
    if (rate > 0) {
        bad |= abh__put(line, sizeof line, &pos, ",\"rate\":");
        bad |= abh__put_number(line, sizeof line, &pos, rate);
    }
    bad |= abh__put(line, sizeof line, &pos, "}\n");
    if (bad) { abh__seterr(c, "subscribe: arguments too long or not finite"); return -1; }
    return abh__send(c, line, pos);
}

int abh_read(abh_client *c, abh_orientation *out)
{
    if (c->q_len == 0 && c->fd >= 0) {
        if (abh__pump(c, 0) != 0) {
            /* the queue may still hold messages that came before the close */
            if (c->q_len == 0) return -1;
        }
    }
    if (c->q_len == 0)
        return c->fd >= 0 ? 0 : -1;
    *out = c->queue[c->q_head];
    c->q_head = (c->q_head + 1) % ABH_QUEUE;
    c->q_len--;
    return 1;
}

/* Send a command (its id appended) and wait for the reply with that id. */
static int abh__command(abh_client *c, const char *body, abh_orientation *out, int timeout_ms)
{
    char line[1024];
    char idtext[32];
    size_t pos = 0;
    long long deadline = abh__now_ms() + timeout_ms;
    long long id = c->next_id++;

    if (c->fd < 0) { abh__seterr(c, "not connected"); return -1; }
    snprintf(idtext, sizeof idtext, ",\"id\":%lld}\n", id);
    if (abh__put(line, sizeof line, &pos, body) || abh__put(line, sizeof line, &pos, idtext)) {
        abh__seterr(c, "command too long");
        return -1;
    }
    c->wait_id = id;
    c->got_reply = 0;
    if (abh__send(c, line, pos) != 0) { c->wait_id = -1; return -1; }
    while (!c->got_reply) {
        long long left = deadline - abh__now_ms();
        if (left <= 0) { c->wait_id = -1; abh__seterr(c, "no reply (timed out)"); return -1; }
        if (abh__pump(c, (int)left) != 0) { c->wait_id = -1; return -1; }
    }
    if (c->reply.type == ABH_MSG_ERROR) {
        snprintf(c->error, sizeof c->error, "daemon: %s", c->reply.error[0] ? c->reply.error : "error");
        return -1;
    }
    if (c->reply.type != ABH_MSG_ORIENTATION) { abh__seterr(c, "unexpected reply"); return -1; }
    if (out) *out = c->reply.o;
    return 0;
}

static int abh__device_cmd(char *body, size_t size, const char *cmd, const char *device)
{
    size_t pos = 0;
    int bad = abh__put(body, size, &pos, "{\"cmd\":\"");
    bad |= abh__put(body, size, &pos, cmd);
    bad |= abh__put(body, size, &pos, "\"");
    if (device) {
        bad |= abh__put(body, size, &pos, ",\"device\":");
        bad |= abh__put_string(body, size, &pos, device);
    }
    return bad ? -1 : (int)pos;
}

int abh_get(abh_client *c, const char *device, abh_orientation *out, int timeout_ms)
{
    char body[512];
    if (abh__device_cmd(body, sizeof body, "get", device) < 0) { abh__seterr(c, "device name too long"); return -1; }
    return abh__command(c, body, out, timeout_ms);
}

int abh_set(abh_client *c, const char *device, const double q[4], abh_orientation *out, int timeout_ms)
{
    char body[768];
    int n = abh__device_cmd(body, sizeof body, "set", device);
    size_t pos;
    int i, bad = 0;
    if (n < 0) { abh__seterr(c, "device name too long"); return -1; }
    pos = (size_t)n;
    bad |= abh__put(body, sizeof body, &pos, ",\"q\":[");
    for (i = 0; i < 4; i++) {
        if (i) bad |= abh__put(body, sizeof body, &pos, ",");
        bad |= abh__put_number(body, sizeof body, &pos, q[i]);
    }
    bad |= abh__put(body, sizeof body, &pos, "]");
    if (bad) { abh__seterr(c, "set: q must be 4 finite numbers"); return -1; }
    return abh__command(c, body, out, timeout_ms);
}

void abh_close(abh_client *c)
{
    if (c->fd >= 0)
        close(c->fd);
    c->fd = -1;
}

#endif /* ARCBALL_HID_IMPLEMENTATION */

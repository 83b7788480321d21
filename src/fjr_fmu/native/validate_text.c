/* Python's numbers and strings as text, for the parameter checks' messages
 * (validate.c, whose header says what the Python does and where the C
 * differs): a growing message, repr and f"{x:g}" of a float, str of an int,
 * repr of a string (fjr_repr, fjr_format_g, fjr_repr_string), and the FMU's
 * names in a message (fjr_fmu_names: fmi.Component._fmu_names).
 */
#if defined(__MINGW32__) && !defined(__USE_MINGW_ANSI_STDIO)
#define __USE_MINGW_ANSI_STDIO 1     /* C99 printf and strtod, correctly rounded */
#endif
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "validate.h"

/* --- a growing message ------------------------------------------------------ */

static void add_n(text_t *t, const char *s, size_t n)
{
    if (t->broken)
        return;
    if (t->len + n + 1 > t->cap) {
        size_t cap = 2 * (t->len + n + 1);
        char *s2 = realloc(t->s, cap);
        if (s2 == NULL) {
            t->broken = 1;
            return;
        }
        t->s = s2;
        t->cap = cap;
    }
    memcpy(t->s + t->len, s, n);
    t->len += n;
    t->s[t->len] = '\0';
}

void add(text_t *t, const char *s) { add_n(t, s, strlen(s)); }

/* --- Python's numbers as text ------------------------------------------------- */

/* The decimal digits of |x| (finite, nonzero) that Python's repr shows:
   the shortest that read back as x, the nearest to x of those. Returns
   their count; x = 0.d1d2... * 10^decpt. */
static int shortest_digits(double x, char digits[20], int *decpt)
{
    char buf[40];
    int p, e, n;
    x = fabs(x);
    for (p = 1; p <= 17; p++) {
        unsigned long long m, top, low, candidate[3];
        int exponent[3], i;
        snprintf(buf, sizeof buf, "%.*e", p - 1, x);     /* the nearest p digits */
        m = 0;
        for (i = 0; buf[i] != 'e'; i++)
            if (buf[i] != '.')
                m = 10 * m + (unsigned long long)(buf[i] - '0');
        e = atoi(buf + i + 1);
        /* Where x is a power of 2 the doubles below lie closer than those
           above: the nearest p digits may miss x while the next ones up
           read back as x. Try the nearest, then both neighbours. */
        for (top = 1, i = 0; i < p; i++)
            top *= 10;
        low = top / 10;
        candidate[0] = m, exponent[0] = e;
        candidate[1] = m + 1, exponent[1] = e;
        candidate[2] = m - 1, exponent[2] = e;
        if (candidate[1] == top)
            candidate[1] = low, exponent[1] = e + 1;
        if (candidate[2] < low)
            candidate[2] = top - 1, exponent[2] = e - 1;
        for (i = 0; i < 3; i++) {
            snprintf(buf, sizeof buf, "%llue%d", candidate[i], exponent[i] - (p - 1));
            if (strtod(buf, NULL) == x) {
                n = snprintf(digits, 20, "%llu", candidate[i]);
                while (n > 1 && digits[n - 1] == '0')
                    digits[--n] = '\0';
                *decpt = exponent[i] + 1;
                return n;
            }
        }
    }
    /* unreachable: 17 digits always read back */
    n = snprintf(digits, 20, "%.0f", 0.0);
    *decpt = 1;
    return n;
}

void copy_out(const char *s, char *out, int size)
{
    size_t n;
    if (size <= 0)
        return;
    n = strlen(s);
    if (n > (size_t)size - 1)
        n = (size_t)size - 1;
    memcpy(out, s, n);
    out[n] = '\0';
}

void repr_into(double x, text_t *t)
{
    char digits[20], buf[48];
    int n, decpt, i, k = 0;
    if (isnan(x)) {
        add(t, "nan");
        return;
    }
    if (signbit(x))
        buf[k++] = '-';
    if (isinf(x) || x == 0.0) {
        strcpy(buf + k, isinf(x) ? "inf" : "0.0");
        add(t, buf);
        return;
    }
    n = shortest_digits(x, digits, &decpt);
    if (decpt <= -4 || decpt > 16) {            /* Python's repr: exponent notation */
        buf[k++] = digits[0];
        if (n > 1) {
            buf[k++] = '.';
            for (i = 1; i < n; i++)
                buf[k++] = digits[i];
        }
        snprintf(buf + k, sizeof buf - (size_t)k, "e%c%02d", decpt - 1 < 0 ? '-' : '+',
                 abs(decpt - 1));
    } else if (decpt <= 0) {                    /* 0.000ddd */
        buf[k++] = '0', buf[k++] = '.';
        for (i = 0; i < -decpt; i++)
            buf[k++] = '0';
        for (i = 0; i < n; i++)
            buf[k++] = digits[i];
        buf[k] = '\0';
    } else {                                    /* ddd.ddd, ddd00.0 */
        for (i = 0; i < (n > decpt ? n : decpt); i++) {
            if (i == decpt)
                buf[k++] = '.';
            buf[k++] = i < n ? digits[i] : '0';
        }
        if (n <= decpt)
            buf[k++] = '.', buf[k++] = '0';
        buf[k] = '\0';
    }
    add(t, buf);
}

void g_into(double x, text_t *t)
{
    char buf[40];
    if (isnan(x))
        add(t, "nan");                          /* Python ignores a NaN's sign */
    else if (isinf(x))
        add(t, x > 0 ? "inf" : "-inf");
    else {
        snprintf(buf, sizeof buf, "%g", x);    /* Python's 'g' is C's */
        add(t, buf);
    }
}

/* str of a Python int held exactly in a double */
void int_into(double x, text_t *t)
{
    char buf[400];
    snprintf(buf, sizeof buf, "%.0f", x == 0.0 ? 0.0 : x);
    add(t, buf);
}

/* --- Python's repr of a string ------------------------------------------------- */

/* The code point of the UTF-8 sequence at s (its length in *n), or -1 if
   it is none. */
static long utf8_point(const unsigned char *s, int *n)
{
    long cp;
    int i, len = s[0] >= 0xF0 && s[0] < 0xF5 ? 4 : s[0] >= 0xE0 ? 3 : s[0] >= 0xC2 ? 2 : 0;
    static const long least[5] = {0, 0, 0x80, 0x800, 0x10000};
    *n = 1;
    if (len == 0)
        return -1;
    cp = s[0] & (0x7F >> len);
    for (i = 1; i < len; i++) {
        if ((s[i] & 0xC0) != 0x80)
            return -1;
        cp = (cp << 6) | (s[i] & 0x3F);
    }
    if (cp < least[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp < 0xE000))
        return -1;
    *n = len;
    return cp;
}

/* Python's str.isprintable, for the characters this file knows: not the
   controls, the spaces but ' ', the line and paragraph separators, the
   usual format characters (Cf) and private use (Co). */
static int printable(long cp)
{
    static const long hidden[][2] = {
        {0x0, 0x1F}, {0x7F, 0xA0}, {0xAD, 0xAD}, {0x600, 0x605}, {0x61C, 0x61C},
        {0x6DD, 0x6DD}, {0x70F, 0x70F}, {0x180E, 0x180E}, {0x1680, 0x1680},
        {0x2000, 0x200F}, {0x2028, 0x202F}, {0x205F, 0x2064}, {0x2066, 0x206F},
        {0x3000, 0x3000}, {0xE000, 0xF8FF}, {0xFEFF, 0xFEFF}, {0xFFF9, 0xFFFB},
        {0xE0001, 0xE0001}, {0xE0020, 0xE007F}, {0xF0000, 0x10FFFF}};
    size_t i;
    for (i = 0; i < sizeof hidden / sizeof hidden[0]; i++)
        if (cp >= hidden[i][0] && cp <= hidden[i][1])
            return 0;
    return 1;
}

void string_into(const char *s, text_t *t)
{
    const unsigned char *u = (const unsigned char *)(s ? s : "");
    char quote = strchr((const char *)u, '\'') && !strchr((const char *)u, '"') ? '"' : '\'';
    char buf[16];
    add_n(t, &quote, 1);
    while (*u) {
        int n = 1;
        long cp = *u < 0x80 ? (long)*u : utf8_point(u, &n);
        if (cp == '\\' || cp == quote)
            snprintf(buf, sizeof buf, "\\%c", (char)cp);
        else if (cp == '\t' || cp == '\n' || cp == '\r')
            snprintf(buf, sizeof buf, "\\%c", cp == '\t' ? 't' : cp == '\n' ? 'n' : 'r');
        else if (cp < 0)                            /* no UTF-8: Python never sees it */
            snprintf(buf, sizeof buf, "\\x%02x", *u);
        else if (printable(cp)) {
            add_n(t, (const char *)u, (size_t)n);
            u += n;
            continue;
        } else if (cp < 0x100)
            snprintf(buf, sizeof buf, "\\x%02lx", cp);
        else if (cp < 0x10000)
            snprintf(buf, sizeof buf, "\\u%04lx", cp);
        else
            snprintf(buf, sizeof buf, "\\U%08lx", cp);
        add(t, buf);
        u += n;
    }
    add_n(t, &quote, 1);
}

void fjr_repr(double x, char *out, int size)
{
    text_t t = {NULL, 0, 0, 0};
    repr_into(x, &t);
    copy_out(t.broken ? "" : t.s, out, size);
    free(t.s);
}

void fjr_format_g(double x, char *out, int size)
{
    text_t t = {NULL, 0, 0, 0};
    g_into(x, &t);
    copy_out(t.broken ? "" : t.s, out, size);
    free(t.s);
}

void fjr_repr_string(const char *s, char *out, int size)
{
    text_t t = {NULL, 0, 0, 0};
    string_into(s, &t);
    copy_out(t.broken ? "" : t.s, out, size);
    free(t.s);
}

/* --- the FMU's names (fmi.Component._fmu_names) ---------------------------------- */

static int word(unsigned char c)
{
    return c == '_' || (c >= '0' && c <= '9') || (c >= 'A' && c <= 'Z') ||
           (c >= 'a' && c <= 'z') || c >= 0x80;
}

/* re.sub(rf"\b{owner}\.(?=\w)", f"{group}.", message) for each group in
   order, into out. */
void fjr_fmu_names(const fjr_description_t *d, const char *message, char *out, int size)
{
    text_t a = {NULL, 0, 0, 0}, b = {NULL, 0, 0, 0};
    int g;
    add(&a, message);
    for (g = 0; g < d->n_groups && !a.broken; g++) {
        const char *owner = d->owners[g], *s = a.s;
        size_t n = strlen(owner), i = 0;
        b.len = 0;
        add(&b, "");
        while (s[i]) {
            if ((i == 0 || !word((unsigned char)s[i - 1])) && strncmp(s + i, owner, n) == 0 &&
                s[i + n] == '.' && word((unsigned char)s[i + n + 1])) {
                add(&b, d->groups[g]);
                add(&b, ".");
                i += n + 1;
            } else
                add_n(&b, s + i++, 1);
        }
        {
            text_t swap = a;
            a = b, b = swap;
        }
    }
    copy_out(a.broken ? "out of memory while writing the message" : a.s, out, size);
    free(a.s);
    free(b.s);
}

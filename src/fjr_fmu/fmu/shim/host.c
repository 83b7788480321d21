/* What a host from elsewhere needs of the shim (see fjr_shim.c's header,
 * point 5): its logger fed as FMI 2.0 says (errors whether or not logging
 * is on, the rest only when it is; a % written %%), for the shim's own
 * messages and as the logger pythonfmu gets; and the resource URI decoded
 * into a folder (pythonfmu strips only "file://" and decodes only %20). */
#include "shim.h"

/* --- what a host from elsewhere needs ---------------------------------------- */

/* A message for the host: errors always, the rest when logging is on;
   handed on whole, a % written %% (FMI 2.0: the message is a format
   string; hosts that read it as text, fmpy's ctypes callbacks, cannot
   expand arguments anyway). */
static void log_text(instance_t *c, fmi2Status status, const char *category, const char *text)
{
    if (!c->host.logger || (status < fmi2Error && !c->logging)) return;
    char out[16384];
    size_t k = 0;
    for (const char *p = text; *p && k + 2 < sizeof out; p++) {
        if (*p == '%') out[k++] = '%';
        out[k++] = *p;
    }
    out[k] = '\0';
    c->host.logger(c->host.componentEnvironment, c->name, status, category ? category : "", out);
}

INTERNAL void shim_log(instance_t *c, fmi2Status status, const char *fmt, ...)
{
    char text[8192];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    log_text(c, status, status >= fmi2Error ? "logStatusError" : "logAll", text);
}

/* The logger pythonfmu gets. Its messages (the slaves' text, its own
   exceptions) come with no arguments: plain text, whatever % they hold. */
INTERNAL void filtered_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                              fmi2String category, fmi2String message, ...)
{
    log_text((instance_t *)env, status, category, message ? message : "");
    (void)name;
}

static int hex_digit(char ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* Whether s is UTF-8 (Python takes the path as UTF-8 text). */
static int utf8(const unsigned char *s)
{
    while (*s) {
        int more = *s < 0x80 ? 0 : (*s & 0xE0) == 0xC0 ? 1 : (*s & 0xF0) == 0xE0 ? 2
                 : (*s & 0xF8) == 0xF0 ? 3 : -1;
        if (more < 0) return 0;
        for (s++; more > 0; more--, s++)
            if ((*s & 0xC0) != 0x80) return 0;
    }
    return 1;
}

/* The folder of a file URI (file:///p, file:/p, file://localhost/p), its
   percent-escapes decoded; NULL (and why) for anything else. */
INTERNAL const char *resource_path(const char *uri, char *out, size_t n, const char **why)
{
    const char *p;
    if (!strncmp(uri, "file://localhost/", 17)) p = uri + 16;
    else if (!strncmp(uri, "file:///", 8)) p = uri + 7;
    else if (!strncmp(uri, "file:/", 6) && uri[6] != '/') p = uri + 5;
    else { *why = "is not a local file URI (file:///, file:/ or file://localhost/)"; return NULL; }
    size_t k = 0;
    for (; *p; p++) {
        int ch = (unsigned char)*p;
        if (ch == '%') {
            int hi = hex_digit(p[1]), lo = hi < 0 ? -1 : hex_digit(p[2]);
            if (lo < 0) { *why = "has a % not followed by two hex digits"; return NULL; }
            ch = hi * 16 + lo;
            p += 2;
            if (ch == 0) { *why = "holds %00"; return NULL; }
        }
        if (k + 1 >= n) { *why = "is too long"; return NULL; }
        out[k++] = (char)ch;
    }
    out[k] = '\0';
    if (!utf8((const unsigned char *)out)) { *why = "is not UTF-8 once decoded"; return NULL; }
    if (strstr(out, "%20")) { *why = "holds %20 once decoded, which pythonfmu would turn into a space"; return NULL; }
    return out;
}

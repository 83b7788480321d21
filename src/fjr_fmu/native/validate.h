/* What the parameter checks' files share (validate.c, validate_text.c,
 * validate_classes.c; description.h declares their API): the growing
 * message and Python's numbers as text, the values a check reads, the
 * field checks, the group and Setup checks. Private to them (FJR_INTERNAL).
 */
#ifndef FJR_VALIDATE_H
#define FJR_VALIDATE_H

#include <stddef.h>

#include "description.h"
#include "internal.h"

/* a growing message */
typedef struct { char *s; size_t len, cap; int broken; } text_t;

/* The values a check reads: values[] and strings[], but for up to three
   value references that hold other values (the arm with its payload). */
typedef struct {
    const double *values;
    const char *const *strings;
    int n;
    int vr[3];
    double x[3];
} view_t;

/* validate_text.c: Python's numbers and strings as text */
FJR_INTERNAL void add(text_t *t, const char *s);
FJR_INTERNAL void copy_out(const char *s, char *out, int size);
FJR_INTERNAL void repr_into(double x, text_t *t);           /* repr(x) */
FJR_INTERNAL void g_into(double x, text_t *t);              /* f"{x:g}" */
FJR_INTERNAL void int_into(double x, text_t *t);            /* str of an int held in x */
FJR_INTERNAL void string_into(const char *s, text_t *t);    /* repr(s) */

/* validate.c: the messages as the Python raises them, a field's check */
FJR_INTERNAL int find_group(const fjr_description_t *d, const char *name);
FJR_INTERNAL int find_field(const fjr_description_t *d, int group, const char *field);
FJR_INTERNAL void range_into(double lo, double hi, int lo_open, int hi_open, int lo_int,
                             int hi_int, text_t *t);
FJR_INTERNAL void fail_real(text_t *t, const char *owner, const char *name, double x);
FJR_INTERNAL double value_of(const view_t *v, int vr);
FJR_INTERNAL int check_field(const fjr_description_t *d, const view_t *v, int vr, text_t *t);

/* validate_classes.c: a group (its fields, then its class's check), Setup.check */
FJR_INTERNAL int check_group(const fjr_description_t *d, const view_t *v, int g, text_t *t);
FJR_INTERNAL int setup_check(const fjr_description_t *d, const view_t *v, int payload, text_t *t);

#endif

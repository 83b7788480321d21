/* What instance.c (the FMI calls' bookkeeping) shares with
 * instance_variables.c (the variables, read and set): private to the two
 * (FJR_INTERNAL). */
#ifndef FJR_INSTANCE_INTERNAL_H
#define FJR_INSTANCE_INTERNAL_H

#include "instance.h"
#include "internal.h"

/* A call that succeeded: the status variable 0, OK. */
FJR_INTERNAL int ok(fjr_instance_t *s);
/* lifecycle.Lifecycle._initialise: the model and the start outputs, each made
   again only when what it comes from changed. */
FJR_INTERNAL int initialise(fjr_instance_t *s);

#endif

/* What fmi2.c (the FMI 2.0 functions) shares with fmi2_states.c (those of
 * the FMU states): what the host holds of an instance, the messages to its
 * logger, a call's status. Private to the two (FJR_INTERNAL). */
#ifndef FJR_FMI2_HOST_H
#define FJR_FMI2_HOST_H

#include "fmi2Functions.h"
#include "instance.h"
#include "internal.h"

typedef struct state_node { fjr_saved_t *saved; struct state_node *next; } state_node_t;

typedef struct {
    fjr_instance_t *s;
    fmi2CallbackFunctions cb;
    int logging;
    state_node_t *states;           /* the FMU states handed out, not yet freed */
} host_t;

#define S(c) (((host_t *)(c))->s)

/* fmi2.c: a message to the host's logger (errors whether or not logging
   is on, a % written %%); a call's status from the instance's 0 or 1 */
FJR_INTERNAL void emit(const fmi2CallbackFunctions *cb, const char *name, int logging,
                       fmi2Status status, const char *text);
FJR_INTERNAL fmi2Status status(int failed);
/* fmi2_states.c: every state the host has not freed, freed */
FJR_INTERNAL void free_states(host_t *h);

#endif

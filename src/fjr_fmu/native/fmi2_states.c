/* The FMI 2.0 FMU state functions of the standalone FMUs (fmi2GetFMUstate
 * ... fmi2DeSerializeFMUstate), once for all three components (fmi2.c has
 * the others): each state a handle the instance keeps in its host's list,
 * so a freed state or another instance's is refused without being touched
 * (it is compared, never read); a deserialised state is checked by the
 * instance (instance_state.c) before its handle is handed out.
 */
#include <stdio.h>
#include <stdlib.h>

#include "fmi2_host.h"

/* --- FMU states ------------------------------------------------------------------------ */

void free_states(host_t *h)
{
    while (h->states) {
        state_node_t *next = h->states->next;
        fjr_state_free(h->states->saved);
        free(h->states);
        h->states = next;
    }
}

static state_node_t *handed(host_t *h, fmi2FMUstate state)
{
    state_node_t *node;
    for (node = h->states; node; node = node->next)
        if (node->saved == state) return node;
    return NULL;
}

static fmi2Status hand_out(host_t *h, fjr_saved_t *saved, fmi2FMUstate *state)
{
    state_node_t *node;
    if (!saved) return fmi2Error;
    node = malloc(sizeof *node);
    if (!node) {
        fjr_state_free(saved);
        return fmi2Error;
    }
    node->saved = saved, node->next = h->states, h->states = node;
    *state = saved;
    return fmi2OK;
}

/* The shim's words for a handle that is not one of this instance's: it is
   compared, never read. */
static fmi2Status unknown_state(fmi2Component c, const char *call, fmi2FMUstate state)
{
    host_t *h = c;
    char text[512];
    snprintf(text, sizeof text, "%s: %s: %p is not a live FMU state of this instance (freed, "
             "of another instance or FMU, or never made)", h->s->name, call, state);
    emit(&h->cb, h->s->name, h->logging, fmi2Error, text);
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    host_t *h = c;
    state_node_t *node;
    if (!c || !state) return fmi2Error;
    if (*state) {                                   /* FMI 2.0: overwrite a state of ours */
        node = handed(h, *state);
        if (!node) return unknown_state(c, "fmi2GetFMUstate", *state);
        fjr_state_save(h->s, node->saved);
        return fmi2OK;
    }
    return hand_out(h, fjr_state_save(h->s, NULL), state);
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    state_node_t *node;
    if (!c) return fmi2Error;
    node = handed(c, state);
    if (!node) return unknown_state(c, "fmi2SetFMUstate", state);
    return status(fjr_state_restore(S(c), node->saved));
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    host_t *h = c;
    state_node_t **at;
    if (!c || !state) return fmi2Error;
    if (!*state) return fmi2OK;
    for (at = &h->states; *at; at = &(*at)->next)
        if ((*at)->saved == *state) {
            state_node_t *node = *at;
            *at = node->next;
            fjr_state_free(node->saved);
            free(node);
            *state = NULL;
            return fmi2OK;
        }
    return unknown_state(c, "fmi2FreeFMUstate", *state);
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    state_node_t *node;
    if (!c || !size) return fmi2Error;
    node = handed(c, state);
    if (!node) return unknown_state(c, "fmi2SerializedFMUstateSize", state);
    *size = fjr_state_size(node->saved);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                             size_t size)
{
    state_node_t *node;
    if (!c || !bytes) return fmi2Error;
    node = handed(c, state);
    if (!node) return unknown_state(c, "fmi2SerializeFMUstate", state);
    if (size < fjr_state_size(node->saved)) {
        fjr_fail(S(c), "serialising an FMU state", "%zu bytes are too few: it takes %zu", size,
                 fjr_state_size(node->saved));
        return fmi2Error;
    }
    fjr_state_bytes(node->saved, (unsigned char *)bytes, size);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                               fmi2FMUstate *state)
{
    if (!c || !state || (size && !bytes)) return fmi2Error;
    return hand_out(c, fjr_state_from_bytes(S(c), (const unsigned char *)bytes, size), state);
}

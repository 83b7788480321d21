/* What component.c (the parameters into the kernels' structs, the model
 * built) shares with component_step.c (the compiled step's view of it, the
 * outputs): private to the two (FJR_INTERNAL). OK and FAILED are instance.h's. */
#ifndef FJR_COMPONENT_H
#define FJR_COMPONENT_H

#include "instance.h"
#include "internal.h"

/* parameters.Robot's fields, each by name (as layout.pack fills them) */
FJR_INTERNAL void robot_of(const fjr_instance_t *s, fjr_robot_t *r);
/* The rest state at A of (robot, wall, task): Setup's checks first */
FJR_INTERNAL int rest(fjr_instance_t *s, const char *what, const fjr_robot_t *r, int payload,
                      double Y[8], double *contact);

#endif

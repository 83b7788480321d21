/* What plant.c (the plant's right-hand side, contact force, end effector
 * and RK4 step) shares with plant_advance.c (its whole communication step
 * with the contact events): private to the two (FJR_INTERNAL). */
#ifndef FJR_PLANT_H
#define FJR_PLANT_H

#include "internal.h"
#include "kernels.h"

typedef struct { double Dh1[2], Jn[2], DJn[2], pen, pen_d, pen_dd0; } terms_t;

/* Plant._terms at Y: what the right-hand side, the force and the guard are made of */
FJR_INTERNAL void terms(const fjr_plant_t *p, const double *Y, terms_t *o);
/* Plant.guard: <= 0 while the contact mode holds, 0 at a contact event */
FJR_INTERNAL double guard(const fjr_plant_t *p, const double *Y, int contact);

#endif

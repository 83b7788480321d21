/* A component's variables, described once in C, as the pythonfmu FMU
 * registers them (fmu/fmi.py, Component.__init__): every parameter (groups
 * in declaration order, fields in dataclass order), then the inputs, then
 * the outputs, then the local Integer "status"; the value reference of a
 * variable is its index in `vars`.
 *
 * The table itself is generated, one per component, from the Python
 * declarations (fjr_fmu.fmu.description.c_source: components.py,
 * declaration.py and the dataclasses of model/parameters.py); nothing here
 * lists a variable. validate.c (with validate_text.c, validate_classes.c)
 * checks parameter values against it with the Python's own messages
 * (model/validated.py, model/parameters.py).
 */
#ifndef FJR_DESCRIPTION_H
#define FJR_DESCRIPTION_H

enum { FJR_T_REAL, FJR_T_INTEGER, FJR_T_BOOLEAN, FJR_T_STRING };
enum { FJR_C_PARAMETER, FJR_C_INPUT, FJR_C_OUTPUT, FJR_C_LOCAL };

typedef struct {
    const char *name;            /* FMI name: "robot.l1", "q_meas[1]", "status" */
    int type, causality;         /* FJR_T_..., FJR_C_... */
    int tunable;                 /* 1: parameter of a tunable group (gains.*) */
    double start;                /* Real/Integer/Boolean start (outputs: 0) */
    const char *start_string;    /* String start, else NULL */
    double lo, hi;               /* parameters: parameters.Range (inf where open-ended) */
    int lo_open, hi_open;
    const char *const *choices;  /* String parameters: the allowed tuple, NULL-ended */
    const char *owner;           /* the dataclass: "Robot" (parameters), else NULL */
    const char *field;           /* the dataclass field: "l1" */
    const char *doc;             /* field metadata "doc" (inputs, outputs: theirs; status: NULL) */
    int group;                   /* index in fjr_description_t.groups, -1: no group */
    /* added to the lead's layout: */
    int lo_int, hi_int;          /* the bound is a Python int: str() prints it whole
                                    ("[0, 2147483647]"), a float bound prints as %g */
} fjr_variable_t;

typedef struct {
    const char *identifier;      /* "FjrPlant" */
    const char *name;            /* "plant" (the declaration's name) */
    int n_vars;                  /* value references 0 .. n_vars - 1, vars[vr] */
    const fjr_variable_t *vars;
    int n_groups;
    const char *const *groups;   /* "robot", "payload", ... in declaration order */
    int status_vr;               /* the local Integer "status" */
    int n_inputs, n_outputs;
    const int *inputs, *outputs; /* their value references in declaration order */
    /* added to the lead's layout: */
    const char *const *owners;   /* per group its dataclass ("Robot"): messages name
                                    "Robot.l1" as "robot.l1" (fmi.Component._fmu_names) */
} fjr_description_t;

/* The component's own table (its generated source defines it). */
extern const fjr_description_t fjr_description;

/* --- validate.c; fjr_repr, fjr_fmu_names, fjr_format_g, fjr_repr_string: validate_text.c
 * `values[vr]` holds every Real, Integer (exactly, as a double) and Boolean,
 * `strings[vr]` every String (NULL reads as ""). Each check returns 0 if
 * the values pass, else 1 with `msg` (`size` bytes, always terminated,
 * truncated if need be) holding what the pythonfmu FMU logs after its
 * "<instance>: initialisation failed: " (fjr_check_finite_parameters:
 * "<instance>: setting variables failed: ").
 */

/* Every group in declaration order, as the FMU builds its parameter
 * dataclasses (lifecycle.Lifecycle._built -> group(g) -> Validated.__post_init__):
 * each field against its Range or choices, then the class's check()
 * (Robot.check); the first failure stops. */
int fjr_check_groups(const fjr_description_t *d, const double *values,
                     const char *const *strings, char *msg, int size);

/* Setup.check on the groups robot, wall, task: the task's points A and B
 * inside the workspace; then Robot.with_payload: the payload's a2 range
 * (and the arm with the payload's inertia, validated again) when `payload`
 * is 1 and the component has a group "payload", else with no payload
 * (parameters.NO_PAYLOAD). Call it after fjr_check_groups passed, where
 * the Python builds a Setup (the plant and the controller build one in
 * build, payload 1 and 0; the estimator only for outputs_held). */
int fjr_check_setup(const fjr_description_t *d, const double *values,
                    const char *const *strings, int payload, char *msg, int size);

/* What fmi.Component._check_finite says when a NaN or an infinity is SET
 * into a Real parameter: "robot.l1 = nan: not a finite number" for the
 * first of `vrs` that is one. `values[i]` is the value for `vrs[i]`, as
 * fmi2SetReal passes them; other variables pass whatever their value. */
int fjr_check_finite_parameters(const fjr_description_t *d, const unsigned int *vrs,
                                const double *values, int n, char *msg, int size);

/* Python's repr(float): the shortest digits that read back as x, in
 * Python's layout ("1.0", "1e-05", "1e+16", "0.0001", "-0.0", "inf", "nan"). */
void fjr_repr(double x, char *out, int size);

/* fmi.Component._fmu_names: each group's dataclass name before a field
 * ("Robot.l1") as the group's ("robot.l1"), as every logged message has it. */
void fjr_fmu_names(const fjr_description_t *d, const char *message, char *out, int size);

/* Python's f"{x:g}" ("0.05", "1e+76", "inf", "-0"). */
void fjr_format_g(double x, char *out, int size);

/* Python's repr(str) of the UTF-8 string s: quotes and escapes as Python
 * chooses them for ASCII; of the non-ASCII characters the C1 controls and
 * the common non-printable ones (spaces other than ' ', line and paragraph
 * separators, the usual format characters, private use) are escaped,
 * every other is taken as printable (Python also escapes unassigned code
 * points); a byte that is no UTF-8 is written \xhh. */
void fjr_repr_string(const char *s, char *out, int size);

#endif

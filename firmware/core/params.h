/*
 * params.h - the firmware's parameters: one table, ArduPilot-style names
 * (most significant word first, <= 16 characters), type, bounds, default.
 *
 * PARAM_LIST(X) is the single source: it defines the struct fields, the
 * MAVLink table and the defaults. Integer-valued params are still stored as
 * float (MAV_PARAM_TYPE_REAL32 on the wire) so every ground station shows
 * them unchanged; PARAM_INT marks values that must be whole numbers.
 */
#ifndef PIVOT_PARAMS_H
#define PIVOT_PARAMS_H

#include <stdint.h>
#include <stdbool.h>

#define PARAM_REAL 0u
#define PARAM_INT 1u

/*        field          name            kind        min      max       default */
#define PARAM_LIST(X)                                                          \
    X(pot1_ofs,      "POT1_OFS",     PARAM_REAL, -200.0f, 200.0f,      0.0f)   \
    X(pot2_ofs,      "POT2_OFS",     PARAM_REAL, -200.0f, 200.0f,      0.0f)   \
    X(pot3_ofs,      "POT3_OFS",     PARAM_REAL, -200.0f, 200.0f,      0.0f)   \
    X(pot4_ofs,      "POT4_OFS",     PARAM_REAL, -200.0f, 200.0f,      0.0f)   \
    X(pot_min,       "POT_MIN",      PARAM_INT,     0.0f, 200.0f,      4.0f)   \
    X(pot_max,       "POT_MAX",      PARAM_INT,   824.0f, 1023.0f,  1019.0f)   \
    X(pot_ofs_max,   "POT_OFS_MAX",  PARAM_REAL,    1.0f, 200.0f,     60.0f)   \
    X(steer_kp,      "STEER_KP",     PARAM_REAL,    0.0f,  50.0f,      6.0f)   \
    X(steer_ki,      "STEER_KI",     PARAM_REAL,    0.0f,  50.0f,      1.0f)   \
    X(steer_kd,      "STEER_KD",     PARAM_REAL,    0.0f,   5.0f,      0.1f)   \
    X(steer_imax,    "STEER_IMAX",   PARAM_REAL,    0.0f,   1.0f,      0.2f)   \
    X(arc_lim_deg,   "ARC_LIM_DEG",  PARAM_REAL,   90.0f, 135.0f,    130.0f)   \
    X(hold_deg,      "DRV_HOLD_DEG", PARAM_REAL,    1.0f,  90.0f,     30.0f)   \
    X(deadband,      "JOY_DEADBAND", PARAM_REAL,    0.0f,   0.5f,     0.05f)   \
    X(wheel_base_in, "GEO_BASE_IN",  PARAM_REAL,    1.0f, 200.0f,     14.0f)   \
    X(track_in,      "GEO_TRACK_IN", PARAM_REAL,    1.0f, 200.0f,     10.0f)   \
    X(drive_mode,    "DRV_MODE",     PARAM_INT,     1.0f,   5.0f,      1.0f)   \
    X(orientation,   "DRV_ORIENT",   PARAM_INT,     1.0f,   4.0f,      1.0f)   \
    X(lft,           "DRV_LFT",      PARAM_INT,    -1.0f,   1.0f,      1.0f)   \
    X(steering,      "STEER_TABLE",  PARAM_INT,     0.0f,   1.0f,      0.0f)   \
    X(fs_link_ms,    "FS_LINK_MS",   PARAM_INT,    20.0f, 10000.0f,  250.0f)   \
    X(fs_can_ms,     "FS_CAN_MS",    PARAM_INT,     5.0f, 10000.0f,   50.0f)   \
    X(fs_gcs_ms,     "FS_GCS_MS",    PARAM_INT,   100.0f, 60000.0f, 3000.0f)   \
    X(stall_ms,      "STALL_MS",     PARAM_INT,    50.0f, 10000.0f,  500.0f)   \
    X(stall_cmd,     "STALL_CMD",    PARAM_REAL,    0.05f,  1.0f,      0.5f)   \
    X(kf_q_angle,    "KF_Q_ANG",     PARAM_REAL,    0.0f,   1.0f,     1e-6f)   \
    X(kf_q_rate,     "KF_Q_RATE",    PARAM_REAL,    0.0f, 100.0f,    0.02f)    \
    X(kf_r,          "KF_R",         PARAM_REAL,   1e-8f,   1.0f,  1.9e-4f)    \
    X(kf_gate,       "KF_GATE",      PARAM_REAL,    0.0f,  100.0f,    5.0f)    \
    X(kf_enable,     "KF_ENABLE",    PARAM_INT,     0.0f,    1.0f,    1.0f)    \
    X(kf_u_rate,     "KF_U_RATE",    PARAM_REAL,    0.0f,  100.0f,   12.0f)    \
    X(kf_u_tau,      "KF_U_TAU",     PARAM_REAL,    0.0f,    1.0f,   0.03f)    \
    X(kf_u_db,       "KF_U_DB",      PARAM_REAL,    0.0f,    0.5f,   0.02f)    \
    X(cal_time_ms,   "CAL_TIME_MS",  PARAM_INT,   100.0f, 60000.0f, 2000.0f)   \
    X(cal_noise_max, "CAL_NOISE_MAX", PARAM_REAL,   0.1f,  50.0f,     10.0f)

typedef struct {
#define PARAM_FIELD(field, name, kind, min, max, def) float field;
    PARAM_LIST(PARAM_FIELD)
#undef PARAM_FIELD
} params_t;

typedef struct {
    char name[17];
    uint8_t kind;
    float min;
    float max;
    float def;
    uint16_t offset; /* of the field in params_t */
} param_def_t;

#define PARAM_COUNT ((uint16_t)(sizeof(params_t) / sizeof(float)))

/* Param indices, from the same list: PARAM_I_pot1_ofs, ..., PARAM_I_COUNT. */
typedef enum {
#define PARAM_INDEX(field, name, kind, min, max, def) PARAM_I_##field,
    PARAM_LIST(PARAM_INDEX)
#undef PARAM_INDEX
    PARAM_I_COUNT
} param_index_t;

/* Defaults into *p. Cannot fail. */
void params_defaults(params_t *p);

/* The definition of param index i, or NULL when i >= PARAM_COUNT. */
const param_def_t *params_def(uint16_t i);

/* Index of the param named id (up to 16 chars, need not be terminated), or -1. */
int params_find(const char *id, uint16_t id_len);

float params_get(const params_t *p, uint16_t i);

/* Set param i to v.
 * Returns 0, PARAMS_EUNKNOWN (no such index), PARAMS_ENAN (v not finite),
 * PARAMS_ERANGE (outside [min, max]), PARAMS_EINT (not a whole number).
 * On any error *p is unchanged. */
#define PARAMS_EUNKNOWN (-1)
#define PARAMS_ENAN (-2)
#define PARAMS_ERANGE (-3)
#define PARAMS_EINT (-4)
int params_set(params_t *p, uint16_t i, float v);

/* Check every value of *p against its bounds (storage load). Returns the
 * index of the first bad value, or -1 when all are valid. */
int params_validate(const params_t *p);

#endif

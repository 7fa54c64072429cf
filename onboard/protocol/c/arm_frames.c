/* The arm bridge's CAN frames in C, with cantools' C source for arm_bridge.dbc
 * (generated into the include directory as arm_bridge.c and .h): every message's bit
 * layout and its signals' decoding are the generated code's. The encoding is cantools'
 * Python encoder's, not the generated *_encode's (which truncate, or with use_round
 * round half away from zero): each value held to the DBC's range, then
 * (value - offset) / scale rounded half to even. The signals go in the DBC's order;
 * conv gives {scale, offset, minimum, maximum} for each, read from the DBC by cantools.
 * onboard/protocol/arm_can.py builds this on first use and calls it with ctypes. */
#include <math.h>
#include "arm_bridge.c"

/* n values held and rounded into raw; nonzero when one is NaN */
static int raws(const double *v, const double *conv, int n, double *raw) {
    for (int i = 0; i < n; i++) {
        const double *c = conv + 4 * i;
        double x = v[i];
        if (isnan(x)) return -1;
        if (c[2] > x) x = c[2]; /* max(x, minimum), then min(x, maximum), as in Python */
        if (c[3] < x) x = c[3];
        raw[i] = nearbyint((x - c[1]) / c[0]);
    }
    return 0;
}

#define ENCODE(msg, n, ...)                                               \
    {                                                                     \
        struct arm_bridge_##msg##_t m;                                    \
        double r[n];                                                      \
        if (raws(v, conv, n, r)) return -2;                               \
        __VA_ARGS__;                                                      \
        return arm_bridge_##msg##_pack(out, &m, 8);                      \
    }

/* Frame id's signals v into out (8 bytes); the frame's length, -1 for an id the DBC
 * does not define, -2 for a NaN value. */
int arm_encode(uint32_t id, const double *v, const double *conv, uint8_t *out) {
    switch (id) {
    case ARM_BRIDGE_ARM_GOAL_FRAME_ID:
        ENCODE(arm_goal, 4, m.goal_position_1 = (int16_t)r[0];
               m.goal_position_2 = (int16_t)r[1]; m.goal_velocity_1 = (int16_t)r[2];
               m.goal_velocity_2 = (int16_t)r[3])
    case ARM_BRIDGE_ARM_TORQUE_ENABLE_FRAME_ID:
        ENCODE(arm_torque_enable, 1, m.torque_enable = (uint8_t)r[0])
    case ARM_BRIDGE_ARM_STATE_FRAME_ID:
        ENCODE(arm_state, 4, m.present_position_1 = (int16_t)r[0];
               m.present_position_2 = (int16_t)r[1]; m.present_velocity_1 = (int16_t)r[2];
               m.present_velocity_2 = (int16_t)r[3])
    case ARM_BRIDGE_ARM_CURRENT_FRAME_ID:
        ENCODE(arm_current, 2, m.present_current_1 = (int16_t)r[0];
               m.present_current_2 = (int16_t)r[1])
    case ARM_BRIDGE_ARM_STATUS_FRAME_ID:
        ENCODE(arm_status, 5, m.torque_enabled = (uint8_t)r[0]; m.moving = (uint8_t)r[1];
               m.hardware_error_1 = (uint8_t)r[2]; m.hardware_error_2 = (uint8_t)r[3];
               m.temperature_max = (uint8_t)r[4])
    case ARM_BRIDGE_ARM_HEARTBEAT_FRAME_ID:
        ENCODE(arm_heartbeat, 2, m.counter = (uint8_t)r[0]; m.mode = (uint8_t)r[1])
    default:
        return -1;
    }
}

#define DECODE(msg, ...)                                                  \
    {                                                                     \
        struct arm_bridge_##msg##_t m;                                    \
        if (arm_bridge_##msg##_unpack(&m, data, size) < 0) return -2;     \
        __VA_ARGS__;                                                      \
        return 0;                                                         \
    }
#define D(msg, sig) arm_bridge_##msg##_##sig##_decode(m.sig)

/* A frame's signals, scaled, into v in the DBC's order: 0, -1 for an id the DBC does
 * not define, -2 for data shorter than the message (longer is decoded, as cantools
 * does by default). */
int arm_decode(uint32_t id, const uint8_t *data, size_t size, double *v) {
    switch (id) {
    case ARM_BRIDGE_ARM_GOAL_FRAME_ID:
        DECODE(arm_goal, v[0] = D(arm_goal, goal_position_1);
               v[1] = D(arm_goal, goal_position_2); v[2] = D(arm_goal, goal_velocity_1);
               v[3] = D(arm_goal, goal_velocity_2))
    case ARM_BRIDGE_ARM_TORQUE_ENABLE_FRAME_ID:
        DECODE(arm_torque_enable, v[0] = D(arm_torque_enable, torque_enable))
    case ARM_BRIDGE_ARM_STATE_FRAME_ID:
        DECODE(arm_state, v[0] = D(arm_state, present_position_1);
               v[1] = D(arm_state, present_position_2);
               v[2] = D(arm_state, present_velocity_1);
               v[3] = D(arm_state, present_velocity_2))
    case ARM_BRIDGE_ARM_CURRENT_FRAME_ID:
        DECODE(arm_current, v[0] = D(arm_current, present_current_1);
               v[1] = D(arm_current, present_current_2))
    case ARM_BRIDGE_ARM_STATUS_FRAME_ID:
        DECODE(arm_status, v[0] = D(arm_status, torque_enabled); v[1] = D(arm_status, moving);
               v[2] = D(arm_status, hardware_error_1); v[3] = D(arm_status, hardware_error_2);
               v[4] = D(arm_status, temperature_max))
    case ARM_BRIDGE_ARM_HEARTBEAT_FRAME_ID:
        DECODE(arm_heartbeat, v[0] = D(arm_heartbeat, counter); v[1] = D(arm_heartbeat, mode))
    default:
        return -1;
    }
}

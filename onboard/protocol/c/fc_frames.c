/* The hot frames in C, with mavgen's C library for the aerocarry dialect (generated
 * from aerocarry.xml beside the Python one): framing, CRC and the fields of the
 * flight-controller link's HIGHRES_IMU, ATTITUDE_QUATERNION and SET_ATTITUDE_TARGET
 * and the mocap bridge's ATT_POS_MOCAP, and packing of those four. Every other frame
 * is handed back whole for pymavlink.
 * onboard/protocol/fc_codec.py builds this on first use and calls it with ctypes. */
#include <string.h>
#include "aerocarry/mavlink.h"

#define REC 40 /* doubles per record: id, sysid, compid, seq, then fields */

typedef struct {
    mavlink_message_t rx;
    mavlink_status_t status;
} fc_parser_t;

int fc_parser_size(void) { return (int)sizeof(fc_parser_t); }

/* A parsed frame's bytes as they came. mavlink_msg_to_send_buffer would trim a MAVLink
 * 2 payload's trailing zeros and keep the checksum of the untrimmed payload: a frame
 * from a sender that does not trim would reach pymavlink with a bad CRC. */
static int as_received(uint8_t *buf, const mavlink_message_t *msg) {
    if (msg->magic == MAVLINK_STX_MAVLINK1) return mavlink_msg_to_send_buffer(buf, msg);
    int n = 0;
    buf[n++] = msg->magic;
    buf[n++] = msg->len;
    buf[n++] = msg->incompat_flags;
    buf[n++] = msg->compat_flags;
    buf[n++] = msg->seq;
    buf[n++] = msg->sysid;
    buf[n++] = msg->compid;
    buf[n++] = msg->msgid & 0xFF;
    buf[n++] = (msg->msgid >> 8) & 0xFF;
    buf[n++] = (msg->msgid >> 16) & 0xFF;
    memcpy(buf + n, _MAV_PAYLOAD(msg), msg->len);
    n += msg->len;
    buf[n++] = (uint8_t)(msg->checksum & 0xFF);
    buf[n++] = (uint8_t)(msg->checksum >> 8);
    if (msg->incompat_flags & MAVLINK_IFLAG_SIGNED) {
        memcpy(buf + n, msg->signature, MAVLINK_SIGNATURE_BLOCK_LEN);
        n += MAVLINK_SIGNATURE_BLOCK_LEN;
    }
    return n;
}

/* Feed n bytes. For each whole frame with a good CRC, one record in rec (max_rec of
 * them): the hot messages' fields in the order fc_codec.py names them; any other
 * message as rec[4] = offset and rec[5] = length of its frame, as it came, into raw
 * (raw_cap bytes: n + MAVLINK_MAX_PACKET_LEN always holds them; max_rec = n / 12 + 1
 * records always suffice). Frames with a bad CRC are counted in *bad. Returns the
 * records written. */
int fc_parse(fc_parser_t *p, const uint8_t *buf, int n, double *rec, int max_rec, uint8_t *raw,
             int raw_cap, int *bad) {
    int k = 0, used = 0;
    mavlink_message_t msg;
    for (int i = 0; i < n; i++) {
        uint8_t r = mavlink_frame_char_buffer(&p->rx, &p->status, buf[i], &msg, NULL);
        if (r == MAVLINK_FRAMING_BAD_CRC || r == MAVLINK_FRAMING_BAD_SIGNATURE) {
            (*bad)++;
            continue;
        }
        if (r != MAVLINK_FRAMING_OK) continue;
        if (k == max_rec) {
            (*bad)++;
            continue;
        }
        double *o = rec + (size_t)k * REC;
        o[0] = msg.msgid;
        o[1] = msg.sysid;
        o[2] = msg.compid;
        o[3] = msg.seq;
        if (msg.msgid == MAVLINK_MSG_ID_HIGHRES_IMU) {
            mavlink_highres_imu_t m;
            mavlink_msg_highres_imu_decode(&msg, &m);
            double f[] = {(double)m.time_usec, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro,
                          m.zgyro, m.xmag, m.ymag, m.zmag, m.abs_pressure, m.diff_pressure,
                          m.pressure_alt, m.temperature, m.fields_updated, m.id};
            memcpy(o + 4, f, sizeof f);
        } else if (msg.msgid == MAVLINK_MSG_ID_ATTITUDE_QUATERNION) {
            mavlink_attitude_quaternion_t m;
            mavlink_msg_attitude_quaternion_decode(&msg, &m);
            double f[] = {m.time_boot_ms, m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed,
                          m.yawspeed, m.repr_offset_q[0], m.repr_offset_q[1],
                          m.repr_offset_q[2], m.repr_offset_q[3]};
            memcpy(o + 4, f, sizeof f);
        } else if (msg.msgid == MAVLINK_MSG_ID_SET_ATTITUDE_TARGET) {
            mavlink_set_attitude_target_t m;
            mavlink_msg_set_attitude_target_decode(&msg, &m);
            double f[] = {m.time_boot_ms, m.target_system, m.target_component, m.type_mask,
                          m.q[0], m.q[1], m.q[2], m.q[3], m.body_roll_rate,
                          m.body_pitch_rate, m.body_yaw_rate, m.thrust};
            memcpy(o + 4, f, sizeof f);
        } else if (msg.msgid == MAVLINK_MSG_ID_ATT_POS_MOCAP) {
            mavlink_att_pos_mocap_t m;
            mavlink_msg_att_pos_mocap_decode(&msg, &m);
            o[4] = (double)m.time_usec;
            for (int j = 0; j < 4; j++) o[5 + j] = m.q[j];
            o[9] = m.x;
            o[10] = m.y;
            o[11] = m.z;
            for (int j = 0; j < 21; j++) o[12 + j] = m.covariance[j];
        } else {
            if (used + MAVLINK_MAX_PACKET_LEN > raw_cap) { /* not with raw_cap >= n + 280 */
                (*bad)++;
                continue;
            }
            int len = as_received(raw + used, &msg);
            o[4] = used;
            o[5] = len;
            used += len;
        }
        k++;
    }
    return k;
}

/* The generated pack functions number frames from channel 0's sequence: set it. */
static int finish(mavlink_message_t *msg, uint8_t *out) {
    return mavlink_msg_to_send_buffer(out, msg);
}

static void set_seq(uint8_t seq) { mavlink_get_channel_status(MAVLINK_COMM_0)->current_tx_seq = seq; }

int fc_pack_set_attitude_target(uint8_t sysid, uint8_t compid, uint8_t seq, uint32_t time_boot_ms,
                                uint8_t target_system, uint8_t target_component,
                                uint8_t type_mask, const float *q, float roll_rate,
                                float pitch_rate, float yaw_rate, float thrust, uint8_t *out) {
    mavlink_message_t msg;
    set_seq(seq);
    mavlink_msg_set_attitude_target_pack(sysid, compid, &msg, time_boot_ms, target_system,
                                         target_component, type_mask, q, roll_rate, pitch_rate,
                                         yaw_rate, thrust);
    return finish(&msg, out);
}

int fc_pack_attitude_quaternion(uint8_t sysid, uint8_t compid, uint8_t seq, uint32_t time_boot_ms,
                                const float *q, const float *rates, const float *repr_offset_q,
                                uint8_t *out) {
    mavlink_message_t msg;
    set_seq(seq);
    mavlink_msg_attitude_quaternion_pack(sysid, compid, &msg, time_boot_ms, q[0], q[1], q[2],
                                         q[3], rates[0], rates[1], rates[2], repr_offset_q);
    return finish(&msg, out);
}

int fc_pack_highres_imu(uint8_t sysid, uint8_t compid, uint8_t seq, uint64_t time_usec,
                        const float *f, uint16_t fields_updated, uint8_t id, uint8_t *out) {
    /* f: xacc, yacc, zacc, xgyro, ygyro, zgyro, xmag, ymag, zmag, abs_pressure,
     * diff_pressure, pressure_alt, temperature */
    mavlink_message_t msg;
    set_seq(seq);
    mavlink_msg_highres_imu_pack(sysid, compid, &msg, time_usec, f[0], f[1], f[2], f[3], f[4],
                                 f[5], f[6], f[7], f[8], f[9], f[10], f[11], f[12],
                                 fields_updated, id);
    return finish(&msg, out);
}

int fc_pack_att_pos_mocap(uint8_t sysid, uint8_t compid, uint8_t seq, uint64_t time_usec,
                          const float *q, float x, float y, float z, const float *covariance,
                          uint8_t *out) {
    mavlink_message_t msg;
    set_seq(seq);
    mavlink_msg_att_pos_mocap_pack(sysid, compid, &msg, time_usec, q, x, y, z, covariance);
    return finish(&msg, out);
}

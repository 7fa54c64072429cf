/* The hot frames in C, with mavgen's C library for the aerocarry dialect (generated
 * from aerocarry.xml beside the Python one): framing, CRC, the fields, and packing
 * (signed where asked) of the flight-controller link's HIGHRES_IMU,
 * ATTITUDE_QUATERNION and SET_ATTITUDE_TARGET, the mocap bridge's ATT_POS_MOCAP, and
 * the radio's AEROCARRY_TRAJECTORY, _FLEET_ESTIMATE, _ENVELOPE, _STATE and
 * _MASS_ESTIMATE. Every other frame is handed back whole for pymavlink. A signed
 * frame's signature is not checked here: it is handed back whole beside its record
 * for onboard/protocol/signing.py's check.
 * onboard/protocol/mav_codec.py builds this on first use and calls it with ctypes. */
#include <string.h>
#include "aerocarry/mavlink.h"

#define REC 40 /* doubles per record: id, sysid, compid, seq, the fields; the last two: */
#define RAW_AT (REC - 2)  /* a signed hot frame's offset in raw */
#define RAW_LEN (REC - 1) /* and its length (0: unsigned) */

typedef struct {
    mavlink_message_t rx;
    mavlink_status_t status;
} mav_parser_t;

/* How to sign a frame packed: the link id, the key and the next timestamp (advanced
 * by one per frame, as pymavlink's and mavgen's signing do). */
typedef struct {
    uint64_t timestamp;
    uint8_t link_id;
    uint8_t key[32];
} mav_signer_t;

int mav_parser_size(void) { return (int)sizeof(mav_parser_t); }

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

static void put_floats(double *o, const float *v, int n) {
    for (int j = 0; j < n; j++) o[j] = v[j];
}

static void put_bytes(double *o, const uint8_t *v, int n) {
    for (int j = 0; j < n; j++) o[j] = v[j];
}

/* A hot message's fields into o (from o[4]), in the order mav_codec.py's FIELDS names
 * them; 0 when msg is not a hot message. */
static int decode_hot(const mavlink_message_t *msg, double *o) {
    double *f = o + 4;
    switch (msg->msgid) {
    case MAVLINK_MSG_ID_HIGHRES_IMU: {
        mavlink_highres_imu_t m;
        mavlink_msg_highres_imu_decode(msg, &m);
        double v[] = {(double)m.time_usec, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro,
                      m.zgyro, m.xmag, m.ymag, m.zmag, m.abs_pressure, m.diff_pressure,
                      m.pressure_alt, m.temperature, m.fields_updated, m.id};
        memcpy(f, v, sizeof v);
        return 1;
    }
    case MAVLINK_MSG_ID_ATTITUDE_QUATERNION: {
        mavlink_attitude_quaternion_t m;
        mavlink_msg_attitude_quaternion_decode(msg, &m);
        double v[] = {m.time_boot_ms, m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed,
                      m.yawspeed};
        memcpy(f, v, sizeof v);
        put_floats(f + 8, m.repr_offset_q, 4);
        return 1;
    }
    case MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: {
        mavlink_set_attitude_target_t m;
        mavlink_msg_set_attitude_target_decode(msg, &m);
        double v[] = {m.time_boot_ms, m.target_system, m.target_component, m.type_mask};
        memcpy(f, v, sizeof v);
        put_floats(f + 4, m.q, 4);
        double w[] = {m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust};
        memcpy(f + 8, w, sizeof w);
        return 1;
    }
    case MAVLINK_MSG_ID_ATT_POS_MOCAP: {
        mavlink_att_pos_mocap_t m;
        mavlink_msg_att_pos_mocap_decode(msg, &m);
        f[0] = (double)m.time_usec;
        put_floats(f + 1, m.q, 4);
        f[5] = m.x;
        f[6] = m.y;
        f[7] = m.z;
        put_floats(f + 8, m.covariance, 21);
        return 1;
    }
    case MAVLINK_MSG_ID_AEROCARRY_TRAJECTORY: {
        mavlink_aerocarry_trajectory_t m;
        mavlink_msg_aerocarry_trajectory_decode(msg, &m);
        f[0] = (double)m.time_usec;
        f[1] = m.target_system;
        f[2] = m.phase;
        put_floats(f + 3, m.q, 8);
        put_floats(f + 11, m.qdot, 8);
        put_floats(f + 19, m.qddot, 8);
        return 1;
    }
    case MAVLINK_MSG_ID_AEROCARRY_STATE: {
        mavlink_aerocarry_state_t m;
        mavlink_msg_aerocarry_state_decode(msg, &m);
        f[0] = (double)m.time_usec;
        f[1] = m.phase;
        put_floats(f + 2, m.q, 8);
        put_floats(f + 10, m.qdot, 8);
        f[18] = m.mass_estimate_kg;
        f[19] = m.local_mass_kg;
        return 1;
    }
    case MAVLINK_MSG_ID_AEROCARRY_MASS_ESTIMATE: {
        mavlink_aerocarry_mass_estimate_t m;
        mavlink_msg_aerocarry_mass_estimate_decode(msg, &m);
        f[0] = (double)m.time_usec;
        f[1] = m.vehicle_id;
        f[2] = m.mass_kg;
        return 1;
    }
    case MAVLINK_MSG_ID_AEROCARRY_FLEET_ESTIMATE: {
        mavlink_aerocarry_fleet_estimate_t m;
        mavlink_msg_aerocarry_fleet_estimate_decode(msg, &m);
        f[0] = (double)m.time_usec;
        f[1] = m.target_system;
        f[2] = m.own_mass_kg;
        f[3] = m.count;
        put_floats(f + 4, m.mass_kg, 8);
        put_bytes(f + 12, m.vehicle_id, 8);
        return 1;
    }
    case MAVLINK_MSG_ID_AEROCARRY_ENVELOPE: {
        mavlink_aerocarry_envelope_t m;
        mavlink_msg_aerocarry_envelope_decode(msg, &m);
        double v[] = {(double)m.time_usec, m.target_system, m.consensus_mass_kg, m.mass_kg,
                      m.x_limit_m, m.z_limit_m, m.x_e_m, m.z_e_m, m.h_x, m.h_z};
        memcpy(f, v, sizeof v);
        return 1;
    }
    }
    return 0;
}

/* Feed n bytes. For each whole frame with a good CRC, one record in rec (max_rec of
 * them): a hot message's fields (decode_hot), and when it is signed the frame as it
 * came into raw at rec[RAW_AT], length rec[RAW_LEN]; any other message as rec[4] =
 * offset and rec[5] = length of its frame, as it came, in raw (raw_cap bytes: n +
 * MAVLINK_MAX_PACKET_LEN always holds them; max_rec = n / 12 + 1 records always
 * suffice). Frames with a bad CRC are counted in *bad. Returns the records written. */
int mav_parse(mav_parser_t *p, const uint8_t *buf, int n, double *rec, int max_rec,
              uint8_t *raw, int raw_cap, int *bad) {
    int k = 0, used = 0;
    mavlink_message_t msg;
    for (int i = 0; i < n; i++) {
        uint8_t r = mavlink_frame_char_buffer(&p->rx, &p->status, buf[i], &msg, NULL);
        if (r == MAVLINK_FRAMING_BAD_CRC || r == MAVLINK_FRAMING_BAD_SIGNATURE) {
            /* a signed frame's bad CRC is reported at its CRC and again after its
             * signature: count the frame once, when it is whole */
            if (p->status.parse_state != MAVLINK_PARSE_STATE_SIGNATURE_WAIT_BAD_CRC) (*bad)++;
            continue;
        }
        if (r != MAVLINK_FRAMING_OK) continue;
        if (k == max_rec || used + MAVLINK_MAX_PACKET_LEN > raw_cap) { /* not with the caps */
            (*bad)++;
            continue;
        }
        double *o = rec + (size_t)k * REC;
        o[0] = msg.msgid;
        o[1] = msg.sysid;
        o[2] = msg.compid;
        o[3] = msg.seq;
        if (decode_hot(&msg, o)) {
            o[RAW_LEN] = 0;
            if (msg.incompat_flags & MAVLINK_IFLAG_SIGNED) {
                int len = as_received(raw + used, &msg);
                o[RAW_AT] = used;
                o[RAW_LEN] = len;
                used += len;
            }
        } else {
            int len = as_received(raw + used, &msg);
            o[4] = used;
            o[5] = len;
            used += len;
        }
        k++;
    }
    return k;
}

static mavlink_signing_t signing;

/* The generated pack functions number frames from channel 0's sequence and sign with
 * its signing: set both. */
static void begin(uint8_t seq, const mav_signer_t *signer) {
    mavlink_status_t *status = mavlink_get_channel_status(MAVLINK_COMM_0);
    status->current_tx_seq = seq;
    status->signing = NULL;
    if (signer != NULL) {
        signing.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
        signing.link_id = signer->link_id;
        signing.timestamp = signer->timestamp;
        memcpy(signing.secret_key, signer->key, sizeof signing.secret_key);
        status->signing = &signing;
    }
}

static void floats(float *out, const double *v, int n) {
    for (int j = 0; j < n; j++) out[j] = (float)v[j];
}

/* A hot message from f, its fields in FIELDS' order (as decode_hot writes them), framed
 * into out with the link's ids and seq, signed when signer is not NULL (its timestamp
 * then advanced). Returns the frame's length; 0 for a message that is not hot. */
int mav_pack(uint32_t msgid, uint8_t sysid, uint8_t compid, uint8_t seq, mav_signer_t *signer,
             const double *f, uint8_t *out) {
    mavlink_message_t msg;
    float a[32]; /* the widest: ATT_POS_MOCAP's q and covariance, 25 */
    uint8_t u[8];
    begin(seq, signer);
    switch (msgid) {
    case MAVLINK_MSG_ID_HIGHRES_IMU:
        mavlink_msg_highres_imu_pack(sysid, compid, &msg, (uint64_t)f[0], f[1], f[2], f[3],
                                     f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11], f[12],
                                     f[13], (uint16_t)f[14], (uint8_t)f[15]);
        break;
    case MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        floats(a, f + 8, 4);
        mavlink_msg_attitude_quaternion_pack(sysid, compid, &msg, (uint32_t)f[0], f[1], f[2],
                                             f[3], f[4], f[5], f[6], f[7], a);
        break;
    case MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
        floats(a, f + 4, 4);
        mavlink_msg_set_attitude_target_pack(sysid, compid, &msg, (uint32_t)f[0], (uint8_t)f[1],
                                             (uint8_t)f[2], (uint8_t)f[3], a, f[8], f[9], f[10],
                                             f[11]);
        break;
    case MAVLINK_MSG_ID_ATT_POS_MOCAP:
        floats(a, f + 1, 4);
        floats(a + 4, f + 8, 21);
        mavlink_msg_att_pos_mocap_pack(sysid, compid, &msg, (uint64_t)f[0], a, f[5], f[6], f[7],
                                       a + 4);
        break;
    case MAVLINK_MSG_ID_AEROCARRY_TRAJECTORY:
        floats(a, f + 3, 24);
        mavlink_msg_aerocarry_trajectory_pack(sysid, compid, &msg, (uint64_t)f[0], (uint8_t)f[1],
                                              (uint8_t)f[2], a, a + 8, a + 16);
        break;
    case MAVLINK_MSG_ID_AEROCARRY_STATE:
        floats(a, f + 2, 16);
        mavlink_msg_aerocarry_state_pack(sysid, compid, &msg, (uint64_t)f[0], (uint8_t)f[1], a,
                                         a + 8, f[18], f[19]);
        break;
    case MAVLINK_MSG_ID_AEROCARRY_MASS_ESTIMATE:
        mavlink_msg_aerocarry_mass_estimate_pack(sysid, compid, &msg, (uint64_t)f[0],
                                                 (uint8_t)f[1], f[2]);
        break;
    case MAVLINK_MSG_ID_AEROCARRY_FLEET_ESTIMATE:
        floats(a, f + 4, 8);
        for (int j = 0; j < 8; j++) u[j] = (uint8_t)f[12 + j];
        mavlink_msg_aerocarry_fleet_estimate_pack(sysid, compid, &msg, (uint64_t)f[0],
                                                  (uint8_t)f[1], f[2], (uint8_t)f[3], a, u);
        break;
    case MAVLINK_MSG_ID_AEROCARRY_ENVELOPE:
        mavlink_msg_aerocarry_envelope_pack(sysid, compid, &msg, (uint64_t)f[0], (uint8_t)f[1],
                                            f[2], f[3], f[4], f[5], f[6], f[7], f[8], f[9]);
        break;
    default:
        mavlink_get_channel_status(MAVLINK_COMM_0)->signing = NULL;
        return 0;
    }
    mavlink_get_channel_status(MAVLINK_COMM_0)->signing = NULL;
    if (signer != NULL) signer->timestamp = signing.timestamp;
    return mavlink_msg_to_send_buffer(out, &msg);
}

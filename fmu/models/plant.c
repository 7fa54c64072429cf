/* The closed chain: N_VEHICLES hexacopters, each with a 2-DoF arm (hinges about the
 * body's y axis, position servos with torque and joint limits), grasping one rigid
 * payload at two points per gripper (the end effector and grasp.finger beyond it along
 * the last link: the object may roll about the link's axis, as in a two-finger grip).
 *
 * Each vehicle has its own mass, inertia, CoM offset, link masses and servo gains (a
 * plant drawn from tolerances differs vehicle by vehicle). Its state is at its CoM; the
 * rotors and the arm's mount are placed from the body frame (B's origin), and the
 * outputs p_WB, v_WB are the body frame's.
 *
 * Coordinates: per vehicle u = (v_CoM in W, omega_B in B, eta_dot 1, 2); the payload
 * u = (v_WO in W, omega_O in O). Frames: W x forward, y left, z up; B body FLU; links
 * x along the link. The equations of motion of each vehicle's tree are assembled from
 * body Jacobians (M = sum J^T M_b J; velocity-product terms by a forward pass), the
 * grasps are springs and dampers between each link point and its payload point.
 *
 * Integration: linearly implicit (semi-implicit) Euler over sub-steps of at most
 * `substep`: the grasp springs and dampers, the servos' P and D and the joint dampers
 * enter the matrix (M + h D + h^2 K) of one dense solve for the whole chain, so stiff
 * grasps are stable at any sub-step; positions then move with the new velocities.
 * Rotor thrusts and drag torques are inputs (from the rotors FMU), held over a step.
 * While `jig` is 1 the vehicles' bodies and the payload are held still; at 2 the payload
 * is held and the grasps are open, the vehicles free (an unloaded calibration hover). */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>
#include "vars.h"

#define N_ROTORS 6
#define NV 8                         /* a vehicle's degrees of freedom */
#define ND (NV * N_VEHICLES + 6)     /* the chain's */
#define PO (NV * N_VEHICLES)         /* the payload's first */
#define V(i, NAME) r[VR_VEHICLE_1_##NAME + (i) * VEHICLE_STRIDE]
#define VP(i, NAME) (&r[VR_VEHICLE_1_##NAME + (i) * VEHICLE_STRIDE])

typedef struct {
    double p[3], q[4], v[3], w[3];  /* position, quaternion wxyz, velocity W, omega B */
} Body;

typedef struct {
    Body base[N_VEHICLES];
    double eta[N_VEHICLES][2], eta_dot[N_VEHICLES][2];
    double goal[N_VEHICLES][2];        /* the servos' internal goals (profiled) */
    double acc_W[N_VEHICLES][3];       /* last base acceleration, for the IMU */
    double tau[N_VEHICLES][2];         /* last servo torques */
    Body payload;
    double anchor_O[N_VEHICLES][2][3]; /* grasp points on the payload, in O */
} ModelState;

int model_init(double *r, ModelState *x, char *msg, size_t n);
int model_step(double *r, ModelState *x, double t, double h, char *msg, size_t n);

/* ---- small vector algebra ---- */
static void cross(const double a[3], const double b[3], double c[3]) {
    double c0 = a[1] * b[2] - a[2] * b[1], c1 = a[2] * b[0] - a[0] * b[2],
           c2 = a[0] * b[1] - a[1] * b[0];
    c[0] = c0; c[1] = c1; c[2] = c2;
}
static double dot(const double a[3], const double b[3]) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static void mat_vec(const double R[9], const double a[3], double b[3]) {
    for (int k = 0; k < 3; k++) b[k] = R[3 * k] * a[0] + R[3 * k + 1] * a[1] + R[3 * k + 2] * a[2];
}
static void mat_t_vec(const double R[9], const double a[3], double b[3]) {
    for (int k = 0; k < 3; k++) b[k] = R[k] * a[0] + R[3 + k] * a[1] + R[6 + k] * a[2];
}
static void quat_to_mat(const double q[4], double R[9]) {
    double w = q[0], a = q[1], b = q[2], c = q[3];
    R[0] = 1 - 2 * (b * b + c * c); R[1] = 2 * (a * b - w * c);     R[2] = 2 * (a * c + w * b);
    R[3] = 2 * (a * b + w * c);     R[4] = 1 - 2 * (a * a + c * c); R[5] = 2 * (b * c - w * a);
    R[6] = 2 * (a * c - w * b);     R[7] = 2 * (b * c + w * a);     R[8] = 1 - 2 * (a * a + b * b);
}
static int normalise(double q[4]) {
    double s = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (!(s > 0.0) || !isfinite(s)) return 1;
    for (int k = 0; k < 4; k++) q[k] /= s;
    return 0;
}
/* q <- q * exp(w h / 2): a turn by body rate w (rad/s) over h (s) */
static void quat_turn(double q[4], const double w[3], double h) {
    double th = sqrt(dot(w, w)) * h, s, c = cos(0.5 * th), d[4];
    s = th > 1e-12 ? sin(0.5 * th) / (th / h) : 0.5 * h;
    d[0] = c; d[1] = w[0] * s; d[2] = w[1] * s; d[3] = w[2] * s;
    double a0 = q[0], a1 = q[1], a2 = q[2], a3 = q[3];
    q[0] = a0 * d[0] - a1 * d[1] - a2 * d[2] - a3 * d[3];
    q[1] = a0 * d[1] + a1 * d[0] + a2 * d[3] - a3 * d[2];
    q[2] = a0 * d[2] - a1 * d[3] + a2 * d[0] + a3 * d[1];
    q[3] = a0 * d[3] + a1 * d[2] - a2 * d[1] + a3 * d[0];
    normalise(q);
}
static double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* ---- one vehicle's kinematics ---- */
typedef struct {
    double R[9];          /* R_WB */
    double wW[3];         /* omega in W */
    double axis[3];       /* both hinges' axis in W (body y) */
    double o1[3], o2[3];  /* joints in W */
    double e1[3], e2[3];  /* link directions in W */
    double R1[9], R2[9];  /* link frames in W */
    double om1[3], om2[3];            /* link angular velocities, W */
    double al1[3], al2[3];            /* their velocity-product accelerations */
    double ao1[3], ao2[3];            /* joints' velocity-product accelerations */
} Kin;

static void rot_y_in(const double R[9], double ang, double out[9]) {
    /* out = R * Ry(ang) */
    double c = cos(ang), s = sin(ang);
    for (int k = 0; k < 3; k++) {
        double x = R[3 * k], y = R[3 * k + 1], z = R[3 * k + 2];
        out[3 * k] = x * c - z * s;
        out[3 * k + 1] = y;
        out[3 * k + 2] = x * s + z * c;
    }
}

static void kinematics(const double *r, const ModelState *x, int i, Kin *k) {
    const Body *b = &x->base[i];
    quat_to_mat(b->q, k->R);
    mat_vec(k->R, b->w, k->wW);
    for (int j = 0; j < 3; j++) k->axis[j] = k->R[3 * j + 1];
    double m_W[3], tmp[3], tmp2[3], m_B[3];
    for (int j = 0; j < 3; j++) m_B[j] = r[VR_ARM_MOUNT_1 + j] - VP(i, COM_1)[j];
    mat_vec(k->R, m_B, m_W);
    rot_y_in(k->R, x->eta[i][0], k->R1);
    rot_y_in(k->R, x->eta[i][0] + x->eta[i][1], k->R2);
    for (int j = 0; j < 3; j++) {
        k->e1[j] = k->R1[3 * j];
        k->e2[j] = k->R2[3 * j];
        k->o1[j] = b->p[j] + m_W[j];
        k->o2[j] = k->o1[j] + r[VR_ARM_LINK_LENGTH_1] * k->e1[j];
    }
    double qd1 = x->eta_dot[i][0], qd2 = x->eta_dot[i][1];
    for (int j = 0; j < 3; j++) k->om1[j] = k->wW[j] + k->axis[j] * qd1;
    for (int j = 0; j < 3; j++) k->om2[j] = k->om1[j] + k->axis[j] * qd2;
    cross(k->wW, k->axis, tmp);
    for (int j = 0; j < 3; j++) k->al1[j] = tmp[j] * qd1;
    cross(k->om1, k->axis, tmp);
    for (int j = 0; j < 3; j++) k->al2[j] = k->al1[j] + tmp[j] * qd2;
    /* ao1 = w x (w x m) */
    cross(k->wW, m_W, tmp);
    cross(k->wW, tmp, k->ao1);
    /* ao2 = ao1 + al1 x d + om1 x (om1 x d), d = o2 - o1 */
    double d[3] = {k->o2[0] - k->o1[0], k->o2[1] - k->o1[1], k->o2[2] - k->o1[2]};
    cross(k->al1, d, tmp);
    cross(k->om1, d, tmp2);
    cross(k->om1, tmp2, m_W);
    for (int j = 0; j < 3; j++) k->ao2[j] = k->ao1[j] + tmp[j] + m_W[j];
}

/* The 3x8 linear Jacobian (world velocity of point x on body `link` 0, 1 or 2) */
static void point_jacobian(const Kin *k, const double p[3], int link, const double x[3],
                           double J[3][NV]) {
    double d[3] = {x[0] - p[0], x[1] - p[1], x[2] - p[2]}, c[3];
    for (int a = 0; a < 3; a++)
        for (int col = 0; col < NV; col++) J[a][col] = 0.0;
    for (int a = 0; a < 3; a++) J[a][a] = 1.0;
    /* -[d]x R: column c is R_c x d ... (e_c x)^T form: w_W x d = -d x (R w) */
    for (int col = 0; col < 3; col++) {
        double Rc[3] = {k->R[col], k->R[3 + col], k->R[6 + col]};
        cross(Rc, d, c);
        for (int a = 0; a < 3; a++) J[a][3 + col] = c[a];
    }
    if (link >= 1) {
        double d1[3] = {x[0] - k->o1[0], x[1] - k->o1[1], x[2] - k->o1[2]};
        cross(k->axis, d1, c);
        for (int a = 0; a < 3; a++) J[a][6] = c[a];
    }
    if (link >= 2) {
        double d2[3] = {x[0] - k->o2[0], x[1] - k->o2[1], x[2] - k->o2[2]};
        cross(k->axis, d2, c);
        for (int a = 0; a < 3; a++) J[a][7] = c[a];
    }
}

/* Velocity-product acceleration of point x on body `link` (W) */
static void point_bias(const Kin *k, const double p[3], int link, const double x[3], double a[3]) {
    double d[3], t1[3], t2[3];
    const double *o = link == 0 ? p : (link == 1 ? k->o1 : k->o2);
    const double *om = link == 0 ? k->wW : (link == 1 ? k->om1 : k->om2);
    const double *al = link == 1 ? k->al1 : k->al2;
    const double *ao = link == 1 ? k->ao1 : k->ao2;
    for (int j = 0; j < 3; j++) d[j] = x[j] - o[j];
    cross(om, d, t1);
    cross(om, t1, t2);
    if (link == 0) {
        for (int j = 0; j < 3; j++) a[j] = t2[j];
        return;
    }
    cross(al, d, t1);
    for (int j = 0; j < 3; j++) a[j] = ao[j] + t1[j] + t2[j];
}

/* ---- the dense system ---- */
typedef struct {
    double A[ND][ND];
    double b[ND];
} System;

static void add_point_mass(System *s, int o, double m, double J[3][NV], const double a_vp[3],
                           const double f_ext[3]) {
    /* M += m J^T J; b += J^T (f_ext - m a_vp) */
    double f[3] = {f_ext[0] - m * a_vp[0], f_ext[1] - m * a_vp[1], f_ext[2] - m * a_vp[2]};
    for (int c1 = 0; c1 < NV; c1++) {
        s->b[o + c1] += J[0][c1] * f[0] + J[1][c1] * f[1] + J[2][c1] * f[2];
        for (int c2 = c1; c2 < NV; c2++) {
            double v = m * (J[0][c1] * J[0][c2] + J[1][c1] * J[1][c2] + J[2][c1] * J[2][c2]);
            s->A[o + c1][o + c2] += v;
            if (c2 != c1) s->A[o + c2][o + c1] += v;
        }
    }
}

/* A link's rotational inertia: Ja = [0 R axis*(link>=1) axis*(link>=2)] (3x8, W),
 * I_W = Rl diag(Il) Rl^T; M += Ja^T I_W Ja; b -= Ja^T (I_W al + om x I_W om). */
static void add_link_rotation(System *s, int o, const Kin *k, int link, const double Il[3]) {
    const double *Rl = link == 1 ? k->R1 : k->R2;
    const double *om = link == 1 ? k->om1 : k->om2;
    const double *al = link == 1 ? k->al1 : k->al2;
    double IW[9];
    for (int a = 0; a < 3; a++)
        for (int c = 0; c < 3; c++)
            IW[3 * a + c] = Rl[3 * a] * Il[0] * Rl[3 * c] + Rl[3 * a + 1] * Il[1] * Rl[3 * c + 1] +
                            Rl[3 * a + 2] * Il[2] * Rl[3 * c + 2];
    double Ja[3][NV];
    memset(Ja, 0, sizeof Ja);
    for (int a = 0; a < 3; a++)
        for (int c = 0; c < 3; c++) Ja[a][3 + c] = k->R[3 * a + c];
    for (int a = 0; a < 3; a++) {
        Ja[a][6] = k->axis[a];
        if (link == 2) Ja[a][7] = k->axis[a];
    }
    double IJ[3][NV];
    for (int a = 0; a < 3; a++)
        for (int c = 3; c < NV; c++)
            IJ[a][c] = IW[3 * a] * Ja[0][c] + IW[3 * a + 1] * Ja[1][c] + IW[3 * a + 2] * Ja[2][c];
    double Iom[3], Ial[3], g[3];
    mat_vec(IW, om, Iom);
    mat_vec(IW, al, Ial);
    cross(om, Iom, g);
    for (int j = 0; j < 3; j++) g[j] += Ial[j];
    for (int c1 = 3; c1 < NV; c1++) {
        s->b[o + c1] -= Ja[0][c1] * g[0] + Ja[1][c1] * g[1] + Ja[2][c1] * g[2];
        for (int c2 = 3; c2 < NV; c2++)
            s->A[o + c1][o + c2] += Ja[0][c1] * IJ[0][c2] + Ja[1][c1] * IJ[1][c2] +
                                    Ja[2][c1] * IJ[2][c2];
    }
}

/* A joint spring-damper on dof d (torque tau0 at the step's start; stiffness k, damping
 * c taken implicitly): b += tau0 - h k qd; A += h c + h^2 k. */
static void add_joint_spring(System *s, int d, double tau0, double k, double c, double qd,
                             double h) {
    s->b[d] += tau0 - h * k * qd;
    s->A[d][d] += h * c + h * h * k;
}

static int cholesky_solve(System *s) {
    double (*A)[ND] = s->A;
    for (int j = 0; j < ND; j++) {
        double d = A[j][j];
        for (int k = 0; k < j; k++) d -= A[j][k] * A[j][k];
        if (!(d > 0.0)) return 1;
        d = sqrt(d);
        A[j][j] = d;
        for (int i = j + 1; i < ND; i++) {
            double v = A[i][j];
            for (int k = 0; k < j; k++) v -= A[i][k] * A[j][k];
            A[i][j] = v / d;
        }
    }
    double *b = s->b;
    for (int i = 0; i < ND; i++) {
        double v = b[i];
        for (int k = 0; k < i; k++) v -= A[i][k] * b[k];
        b[i] = v / A[i][i];
    }
    for (int i = ND - 1; i >= 0; i--) {
        double v = b[i];
        for (int k = i + 1; k < ND; k++) v -= A[k][i] * b[k];
        b[i] = v / A[i][i];
    }
    return 0;
}

/* ---- the grasp points ---- */
static void link_points(const double *r, const Kin *k, double pts[2][3]) {
    double L2 = r[VR_ARM_LINK_LENGTH_2], f = r[VR_GRASP_FINGER];
    for (int j = 0; j < 3; j++) {
        pts[0][j] = k->o2[j] + L2 * k->e2[j];
        pts[1][j] = k->o2[j] + (L2 + f) * k->e2[j];
    }
}

/* a rotor's position from vehicle i's CoM, in B */
static void rotor_position(const double *r, int i, int rotor, double rho[3]) {
    double a = (30.0 + 60.0 * rotor) * 3.14159265358979323846 / 180.0;
    rho[0] = r[VR_HEXA_ARM_LENGTH] * cos(a) - VP(i, COM_1)[0];
    rho[1] = r[VR_HEXA_ARM_LENGTH] * sin(a) - VP(i, COM_1)[1];
    rho[2] = -VP(i, COM_1)[2];
}

/* held: 0 free, 1 the jig holds vehicles and payload, 2 it holds the payload alone and
 * the grasps are open */
static int substep(double *r, ModelState *x, double h, int jig) {
    const int held = jig == 1, payload_held = jig != 0, grasped = jig != 2;
    System s;
    memset(&s, 0, sizeof s);
    const double g = r[VR_GRAVITY];
    const double ks = r[VR_GRASP_STIFFNESS], cs = r[VR_GRASP_DAMPING];
    Kin kin[N_VEHICLES];
    double PR[9];
    Body *P = &x->payload;
    quat_to_mat(P->q, PR);
    double PwW[3];
    mat_vec(PR, P->w, PwW);
    for (int i = 0; i < N_VEHICLES; i++) {
        int o = NV * i;
        Kin *k = &kin[i];
        const Body *b = &x->base[i];
        kinematics(r, x, i, k);
        double J[3][NV], a_vp[3], f[3] = {0.0, 0.0, 0.0};
        /* the body: mass at the CoM, inertia diagonal in B */
        double m0 = V(i, MASS);
        f[2] = -m0 * g;
        for (int a = 0; a < 3; a++) s.b[o + a] += f[a];
        for (int a = 0; a < 3; a++) s.A[o + a][o + a] += m0;
        const double *I0 = VP(i, INERTIA_1);
        double Iw[3] = {I0[0] * b->w[0], I0[1] * b->w[1], I0[2] * b->w[2]}, gyro[3];
        cross(b->w, Iw, gyro);
        for (int a = 0; a < 3; a++) {
            s.A[o + 3 + a][o + 3 + a] += I0[a];
            s.b[o + 3 + a] -= gyro[a];
        }
        /* the arm's base at the mount, and the links */
        f[2] = -r[VR_ARM_BASE_MASS] * g;
        point_jacobian(k, b->p, 0, k->o1, J);
        point_bias(k, b->p, 0, k->o1, a_vp);
        add_point_mass(&s, o, r[VR_ARM_BASE_MASS], J, a_vp, f);
        for (int l = 1; l <= 2; l++) {
            double m = VP(i, LINK_MASS_1)[l - 1], len = r[VR_ARM_LINK_LENGTH_1 + l - 1];
            double lc = r[VR_ARM_LINK_COM_1 + l - 1];
            const double *e = l == 1 ? k->e1 : k->e2, *oj = l == 1 ? k->o1 : k->o2;
            double c[3] = {oj[0] + lc * e[0], oj[1] + lc * e[1], oj[2] + lc * e[2]};
            f[2] = -m * g;
            point_jacobian(k, b->p, l, c, J);
            point_bias(k, b->p, l, c, a_vp);
            add_point_mass(&s, o, m, J, a_vp, f);
            double Il[3] = {1e-6, m * len * len / 12.0, m * len * len / 12.0};
            add_link_rotation(&s, o, k, l, Il);
        }
        /* rotors: thrust along body z at each rotor, drag torque about it */
        double F = 0.0, T[3] = {0.0, 0.0, 0.0};
        for (int rot = 0; rot < N_ROTORS; rot++) {
            double fk = VP(i, THRUST_1)[rot], rho[3], t[3], fz[3] = {0.0, 0.0, fk};
            rotor_position(r, i, rot, rho);
            cross(rho, fz, t);
            F += fk;
            T[0] += t[0];
            T[1] += t[1];
            T[2] += t[2] + (rot % 2 == 0 ? -1.0 : 1.0) * VP(i, DRAG_TORQUE_1)[rot];
        }
        double Fz[3] = {0.0, 0.0, F}, FW[3];
        mat_vec(k->R, Fz, FW);
        for (int a = 0; a < 3; a++) {
            s.b[o + a] += FW[a];
            s.b[o + 3 + a] += T[a];
        }
        /* servos (P and D implicit unless saturated), joint dampers and limits */
        for (int j = 0; j < 2; j++) {
            int d = o + 6 + j;
            double q = x->eta[i][j], qd = x->eta_dot[i][j];
            double kp = V(i, SERVO_KP), kd = V(i, SERVO_KD), tmax = r[VR_SERVO_TORQUE_MAX];
            double tau = kp * (x->goal[i][j] - q) - kd * qd;
            if (fabs(tau) <= tmax) {
                add_joint_spring(&s, d, tau, kp, kd, qd, h);
            } else {
                tau = clamp(tau, -tmax, tmax);
                add_joint_spring(&s, d, tau, 0.0, 0.0, qd, h);
            }
            x->tau[i][j] = tau;
            add_joint_spring(&s, d, -r[VR_ARM_JOINT_DAMPING] * qd, 0.0, r[VR_ARM_JOINT_DAMPING],
                             qd, h);
            double lo = r[VR_ARM_JOINT_MIN_1 + j], hi = r[VR_ARM_JOINT_MAX_1 + j];
            double kl = r[VR_LIMIT_STIFFNESS], cl = r[VR_LIMIT_DAMPING];
            if (q < lo) add_joint_spring(&s, d, kl * (lo - q) - cl * qd, kl, cl, qd, h);
            if (q > hi) add_joint_spring(&s, d, kl * (hi - q) - cl * qd, kl, cl, qd, h);
        }
        /* the grasp springs: G = [J_link | -J_payload]; force on the link
         * F = -k d - (c + h k) G u, and A += h (c + h k) G^T G */
        double pts[2][3];
        link_points(r, k, pts);
        for (int a = 0; a < 2 && grasped; a++) {
            double JL[3][NV], JP[3][6], xp[3], dp[3], G[3][NV + 6];
            mat_vec(PR, x->anchor_O[i][a], dp);
            for (int j = 0; j < 3; j++) xp[j] = P->p[j] + dp[j];
            point_jacobian(k, b->p, 2, pts[a], JL);
            for (int row = 0; row < 3; row++)
                for (int col = 0; col < 6; col++) JP[row][col] = 0.0;
            for (int row = 0; row < 3; row++) JP[row][row] = 1.0;
            for (int col = 0; col < 3; col++) {
                double Rc[3] = {PR[col], PR[3 + col], PR[6 + col]}, c[3];
                cross(Rc, dp, c);
                for (int row = 0; row < 3; row++) JP[row][3 + col] = c[row];
            }
            for (int row = 0; row < 3; row++) {
                for (int col = 0; col < NV; col++) G[row][col] = JL[row][col];
                for (int col = 0; col < 6; col++) G[row][NV + col] = -JP[row][col];
            }
            double u[NV + 6];
            for (int j = 0; j < 3; j++) {
                u[j] = b->v[j];
                u[3 + j] = b->w[j];
                u[NV + j] = P->v[j];
                u[NV + 3 + j] = P->w[j];
            }
            u[6] = x->eta_dot[i][0];
            u[7] = x->eta_dot[i][1];
            double ce = cs + h * ks, Fl[3];
            for (int row = 0; row < 3; row++) {
                double dv = 0.0;
                for (int col = 0; col < NV + 6; col++) dv += G[row][col] * u[col];
                Fl[row] = -ks * (pts[a][row] - xp[row]) - ce * dv;
            }
            int idx[NV + 6];
            for (int col = 0; col < NV; col++) idx[col] = o + col;
            for (int col = 0; col < 6; col++) idx[NV + col] = PO + col;
            for (int c1 = 0; c1 < NV + 6; c1++) {
                s.b[idx[c1]] += G[0][c1] * Fl[0] + G[1][c1] * Fl[1] + G[2][c1] * Fl[2];
                for (int c2 = 0; c2 < NV + 6; c2++)
                    s.A[idx[c1]][idx[c2]] += h * ce *
                        (G[0][c1] * G[0][c2] + G[1][c1] * G[1][c2] + G[2][c1] * G[2][c2]);
            }
        }
    }
    /* the payload: mass and inertia (in O), gravity, gyroscopic term */
    const double mP = r[VR_PAYLOAD_MASS], *In = &r[VR_PAYLOAD_INERTIA_1];
    double IP[9] = {In[0], In[3], In[4], In[3], In[1], In[5], In[4], In[5], In[2]};
    s.b[PO + 2] -= mP * g;
    double Iw[3], gyro[3];
    mat_vec(IP, P->w, Iw);
    cross(P->w, Iw, gyro);
    for (int a = 0; a < 3; a++) {
        s.A[PO + a][PO + a] += mP;
        for (int c = 0; c < 3; c++) s.A[PO + 3 + a][PO + 3 + c] += IP[3 * a + c];
        s.b[PO + 3 + a] -= gyro[a];
    }
    /* the jig: bodies held (their rows and columns replaced by the identity) */
    if (payload_held) {
        for (int d = held ? 0 : PO; d < ND; d++) {
            int vehicle_body = d < PO && (d % NV) < 6;
            if (!vehicle_body && d < PO) continue;
            for (int c = 0; c < ND; c++) s.A[d][c] = s.A[c][d] = 0.0;
            s.A[d][d] = 1.0;
            s.b[d] = 0.0;
        }
    }
    if (cholesky_solve(&s)) return 1;
    /* semi-implicit Euler: velocities, then positions with them */
    for (int i = 0; i < N_VEHICLES; i++) {
        Body *b = &x->base[i];
        const double *a = &s.b[NV * i];
        for (int j = 0; j < 3; j++) {
            b->v[j] = held ? 0.0 : b->v[j] + h * a[j];
            b->w[j] = held ? 0.0 : b->w[j] + h * a[3 + j];
            x->acc_W[i][j] = held ? 0.0 : a[j];
            b->p[j] += h * b->v[j];
        }
        quat_turn(b->q, b->w, h);
        for (int j = 0; j < 2; j++) {
            x->eta_dot[i][j] += h * a[6 + j];
            x->eta[i][j] += h * x->eta_dot[i][j];
        }
    }
    const double *a = &s.b[PO];
    for (int j = 0; j < 3; j++) {
        P->v[j] = payload_held ? 0.0 : P->v[j] + h * a[j];
        P->w[j] = payload_held ? 0.0 : P->w[j] + h * a[3 + j];
        P->p[j] += h * P->v[j];
    }
    quat_turn(P->q, P->w, h);
    return 0;
}

static void outputs(double *r, const ModelState *x) {
    for (int i = 0; i < N_VEHICLES; i++) {
        Kin k;
        kinematics(r, x, i, &k);
        const Body *b = &x->base[i];
        double sf_W[3] = {x->acc_W[i][0], x->acc_W[i][1], x->acc_W[i][2] + r[VR_GRAVITY]};
        mat_t_vec(k.R, sf_W, VP(i, SPECIFIC_FORCE_B_1));
        double c_W[3], wxc[3]; /* the CoM from the body frame, in W */
        mat_vec(k.R, VP(i, COM_1), c_W);
        cross(k.wW, c_W, wxc);
        for (int j = 0; j < 3; j++) {
            VP(i, P_WB_1)[j] = b->p[j] - c_W[j];
            VP(i, V_WB_1)[j] = b->v[j] - wxc[j];
            VP(i, OMEGA_B_1)[j] = b->w[j];
            VP(i, P_WE_1)[j] = k.o2[j] + r[VR_ARM_LINK_LENGTH_2] * k.e2[j];
        }
        for (int j = 0; j < 9; j++) VP(i, R_WB_1)[j] = k.R[j];
        for (int j = 0; j < 2; j++) {
            VP(i, ETA_1)[j] = x->eta[i][j];
            VP(i, ETA_DOT_1)[j] = x->eta_dot[i][j];
            VP(i, SERVO_TORQUE_1)[j] = x->tau[i][j];
        }
    }
    const Body *P = &x->payload;
    quat_to_mat(P->q, &r[VR_PAYLOAD_R_WO_1]);
    mat_vec(&r[VR_PAYLOAD_R_WO_1], P->w, &r[VR_PAYLOAD_OMEGA_W_1]);
    for (int j = 0; j < 3; j++) {
        r[VR_PAYLOAD_P_WO_1 + j] = P->p[j];
        r[VR_PAYLOAD_V_WO_1 + j] = P->v[j];
    }
}

int model_init(double *r, ModelState *x, char *msg, size_t n) {
    memset(x, 0, sizeof *x);
    static const struct { int vr; const char *name; } positive[] = {
        {VR_PAYLOAD_MASS, "payload.mass"}, {VR_SUBSTEP, "substep"},
        {VR_SERVO_RATE_MAX, "servo.rate_max"}, {VR_ARM_LINK_LENGTH_1, "arm.link_length[1]"},
        {VR_ARM_LINK_LENGTH_2, "arm.link_length[2]"},
    };
    for (size_t k = 0; k < sizeof positive / sizeof positive[0]; k++) {
        if (!(r[positive[k].vr] > 0.0)) {
            snprintf(msg, n, "plant: parameter %s = %g must be > 0", positive[k].name,
                     r[positive[k].vr]);
            return 2;
        }
    }
    static const struct { int vr; const char *name; } per_vehicle[] = { /* vehicle 1's */
        {VR_VEHICLE_1_MASS, "mass"},
        {VR_VEHICLE_1_INERTIA_1, "inertia[1]"},
        {VR_VEHICLE_1_INERTIA_2, "inertia[2]"},
        {VR_VEHICLE_1_INERTIA_3, "inertia[3]"},
        {VR_VEHICLE_1_LINK_MASS_1, "link_mass[1]"},
        {VR_VEHICLE_1_LINK_MASS_2, "link_mass[2]"},
    };
    for (int i = 0; i < N_VEHICLES; i++) {
        for (size_t k = 0; k < sizeof per_vehicle / sizeof per_vehicle[0]; k++) {
            double value = r[per_vehicle[k].vr + i * VEHICLE_STRIDE];
            if (!(value > 0.0)) {
                snprintf(msg, n, "plant: parameter vehicle[%d].%s = %g must be > 0", i + 1,
                         per_vehicle[k].name, value);
                return 2;
            }
        }
        Body *b = &x->base[i];
        memcpy(b->q, VP(i, QUAT0_WB_1), sizeof b->q);
        if (normalise(b->q)) {
            snprintf(msg, n, "plant: vehicle[%d].quat0_WB is not a rotation", i + 1);
            return 2;
        }
        double R[9], c_W[3]; /* the state is at the CoM, the start is the body frame's */
        quat_to_mat(b->q, R);
        mat_vec(R, VP(i, COM_1), c_W);
        for (int j = 0; j < 3; j++) b->p[j] = VP(i, P0_WB_1)[j] + c_W[j];
        for (int j = 0; j < 2; j++) x->eta[i][j] = x->goal[i][j] = VP(i, ETA0_1)[j];
    }
    memcpy(x->payload.p, &r[VR_PAYLOAD_P0_WO_1], sizeof x->payload.p);
    memcpy(x->payload.q, &r[VR_PAYLOAD_QUAT0_WO_1], sizeof x->payload.q);
    if (normalise(x->payload.q)) {
        snprintf(msg, n, "plant: payload.quat0_WO is not a rotation");
        return 2;
    }
    /* the grasp points on the payload: where the link points are at the start */
    double PR[9];
    quat_to_mat(x->payload.q, PR);
    for (int i = 0; i < N_VEHICLES; i++) {
        Kin k;
        double pts[2][3];
        kinematics(r, x, i, &k);
        link_points(r, &k, pts);
        for (int a = 0; a < 2; a++) {
            double d[3] = {pts[a][0] - x->payload.p[0], pts[a][1] - x->payload.p[1],
                           pts[a][2] - x->payload.p[2]};
            mat_t_vec(PR, d, x->anchor_O[i][a]);
        }
    }
    outputs(r, x);
    return 0;
}

int model_step(double *r, ModelState *x, double t, double h, char *msg, size_t n) {
    if (r[VR_FATAL_AT] >= 0.0 && t + 1e-12 >= r[VR_FATAL_AT]) {
        snprintf(msg, n, "plant: fatal error requested at t = %g s", t);
        return 4; /* Fatal */
    }
    if (r[VR_ERROR_AT] >= 0.0 && t + 1e-12 >= r[VR_ERROR_AT]) {
        snprintf(msg, n, "plant: error requested at t = %g s", t);
        return 3;
    }
    if (!(h > 0.0)) {
        snprintf(msg, n, "plant: step size %g s", h);
        return 3;
    }
    for (int i = 0; i < N_VEHICLES; i++) {
        for (int k = 0; k < 2 * N_ROTORS + 4; k++) {
            if (!isfinite(VP(i, THRUST_1)[k])) {
                snprintf(msg, n, "plant: vehicle[%d] input %d (thrust, drag, servo) not finite",
                         i + 1, k + 1);
                return 3;
            }
        }
        for (int j = 0; j < 2; j++) { /* the servo's goal profile */
            double rate = fabs(VP(i, SERVO_RATE_1)[j]), top = r[VR_SERVO_RATE_MAX];
            rate = rate == 0.0 ? top : (rate < top ? rate : top);
            x->goal[i][j] += clamp(VP(i, SERVO_GOAL_1)[j] - x->goal[i][j], -rate * h, rate * h);
        }
    }
    int jig = r[VR_JIG] > 1.5 ? 2 : r[VR_JIG] > 0.5;
    int steps = (int)ceil(h / r[VR_SUBSTEP] - 1e-9);
    if (steps < 1) steps = 1;
    for (int k = 0; k < steps; k++) {
        if (substep(r, x, h / steps, jig)) {
            snprintf(msg, n, "plant: the chain's mass matrix is not positive definite at t = %g s",
                     t);
            return 3;
        }
    }
    for (int i = 0; i < N_VEHICLES; i++) {
        for (int j = 0; j < 3; j++) {
            if (!isfinite(x->base[i].p[j]) || fabs(x->base[i].p[j]) > 1e6) {
                snprintf(msg, n, "plant: vehicle[%d] diverged at t = %g s", i + 1, t);
                return 3;
            }
        }
    }
    outputs(r, x);
    return 0;
}

#include "fmi2_slave.c"

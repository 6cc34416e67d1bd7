/*
 * The balancer's per-tick arithmetic in C: the same equations as the numpy modules
 * (robot.RobotModel.update, core.impedance, core.torque, core.wrench_qp,
 * balancing.BalancerAlgorithm.tick), which stay the reference and the test oracle.
 *
 * Henze, Roa, Ott (IJRR 2016):
 *   stage 1: the quantities in CoM coordinates (10)-(12), the CoM/hip impedance (19)
 *            and the end-effector impedances (20) with their spring torques (46);
 *   stage 2: the desired CoM wrench, the right side of (25); the null-space torque
 *            N tau_Null^imp of (37)-(39); the QP (26)-(33) with its shift to the
 *            min-norm point of G~ F = W_c;
 *   post:    tau = J^T (ff_2 - F^opt) + N tau_Null^imp (35)/(37), clamped, the
 *            residuals of (28)/(29), and how far the end-effector frames are from
 *            their reference positions (the balancer's contact supervision).
 *
 * Every array lives in a workspace owned by Python (toro_balance/kernel.py), addressed
 * through tb_ws.buf[] in the order of BUFFER_NAMES below; all matrices are row-major.
 * No allocation, no global state.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include <math.h>
#include <string.h>
#include <time.h>

#define NINT 3
#define NDIM 6
#define NSCAL 2
#define ROWS 17 /* rows of the contact model per end effector (core.contact) */
#define BIG 1e30 /* DAQP's "no bound" */

/* The hot entry points are compiled twice, for AVX2 and for baseline x86-64, with
 * the helpers they call inlined (flatten), and the dynamic loader picks one for the
 * CPU (function multiversioning, Linux/ELF only). The results are the same bits:
 * neither clone has FMA (AVX2 alone does not enable it, and the build passes
 * -ffp-contract=off) and neither reassociates sums; the wider vectors only run the
 * independent iterations of a loop four at a time. (-DTB_NO_CLONES builds the
 * baseline alone: the tests compare the two.) */
#if defined(__linux__) && defined(__x86_64__) && defined(__has_attribute) && \
    !defined(TB_NO_CLONES)
#if __has_attribute(target_clones) && __has_attribute(flatten)
#define TB_HOT __attribute__((target_clones("avx2", "default"), flatten))
#endif
#endif
#ifndef TB_HOT
#define TB_HOT
#endif

static const char *BUFFER_NAMES[] = {
    /* inputs from the plant queries */
    "M_D", "J_D", "v", "p_WC", "p_WE", "R_WE", "R_WB", "w_WB", "q_j", "v_j",
    /* the reference vector (signals.ReferenceLayout) */
    "ref",
    /* assignment-dependent (cached in Python), feed-forward */
    "qb", "qi", "ub_c", "w", "ff1", "ff2",
    /* constants */
    "K_c", "D_c", "L_c", "B_c", "K", "D", "L", "B", "Q_c", "C", "mg", "q0", "K_null",
    "D_null", "tau_max", "tau_max_rows",
    /* stage 1 outputs */
    "J", "M22", "J_bc", "V_WE", "v_WC", "G", "F_c_imp", "targets", "R_c_des", "R_des",
    /* stage 2 outputs */
    "W_c", "tau_null", "H", "g", "A", "lb", "ub", "x_shift", "g_s", "lo", "hi",
    /* post: input F, outputs */
    "F", "tau", "F_local", "res",
    /* scratch */
    "work_n", "work_m", "work_nm", "work_mm", "work_nn",
};

enum {
    M_D, J_D, V, P_WC, P_WE, R_WE, R_WB, W_WB, Q_J, V_J,
    REF,
    QB, QI, UB_C, W, FF1, FF2,
    K_C, D_C, L_C, B_C, KK, DD, LL, BB, Q_C, CC, MG, Q0, K_NULL,
    D_NULL, TAU_MAX, TAU_MAX_ROWS,
    JJ, M22, J_BC, V_WE, V_WC, GG, F_C_IMP, TARGETS, R_C_DES, R_DES,
    W_C, TAU_NULL, HH, G_LIN, AA, LB, UB, X_SHIFT, G_S, LO, HI,
    FF, TAU, F_LOCAL, RES,
    WORK_N, WORK_M, WORK_NM, WORK_MM, WORK_NN,
    NBUF
};
_Static_assert(sizeof(BUFFER_NAMES) / sizeof(BUFFER_NAMES[0]) == NBUF,
               "BUFFER_NAMES and the buffer enum differ");
/* signals.ReferenceLayout: [p, v, a of the CoM (9) | quat, w, wdot of the hip (10) |
 * per end effector: p, quat, v, w, a, wdot, F_d (25)] */
#define REF_EE0 19
#define REF_EE 25

static const char *INT_NAMES[NINT] = {"jv", "keep", "servo"};
enum { JV, KEEP, SERVO };
/* dims: nv, n (joints), k (end effectors), vs (base velocity start), nkeep, nrows */
enum { NV, N, K, VS, NKEEP, NROWS };
/* scalars: total mass, null-space damping rho */
enum { MASS, RHO };

typedef struct {
    int dim[NDIM];
    double scal[NSCAL];
    int *ibuf[NINT];
    double *buf[NBUF];
} tb_ws;

#ifndef TB_SOURCE_HASH
#define TB_SOURCE_HASH "unknown"
#endif
const char *tb_source_hash(void) { return TB_SOURCE_HASH; }
int tb_num_buffers(void) { return NBUF; }
int tb_num_ints(void) { return NINT; }
const char *tb_buffer_name(int i) { return (i >= 0 && i < NBUF) ? BUFFER_NAMES[i] : ""; }
const char *tb_int_name(int i) { return (i >= 0 && i < NINT) ? INT_NAMES[i] : ""; }
int tb_struct_size(void) { return (int)sizeof(tb_ws); }

/* ------------------------------------------------------------------ dense helpers */

/* In-place Cholesky A = L L^T of an n x n SPD matrix (lower triangle). 0 on success;
 * -1 when a pivot falls below 1e-12 of its diagonal entry (numerically singular). */
static int chol(int n, double *A) {
    for (int j = 0; j < n; j++) {
        const double a_jj = A[j * n + j];
        double s = a_jj;
        for (int p = 0; p < j; p++) s -= A[j * n + p] * A[j * n + p];
        if (!(s > 1e-12 * a_jj) || !isfinite(s)) return -1;
        double d = sqrt(s);
        A[j * n + j] = d;
        for (int i = j + 1; i < n; i++) {
            double t = A[i * n + j];
            for (int p = 0; p < j; p++) t -= A[i * n + p] * A[j * n + p];
            A[i * n + j] = t / d;
        }
    }
    return 0;
}

/* Solve L L^T X = B in place, B n x r row-major. */
static void chol_solve(int n, const double *L, int r, double *B) {
    for (int i = 0; i < n; i++) {
        double *bi = B + i * r;
        for (int p = 0; p < i; p++) {
            double l = L[i * n + p];
            const double *bp = B + p * r;
            for (int c = 0; c < r; c++) bi[c] -= l * bp[c];
        }
        double d = L[i * n + i];
        for (int c = 0; c < r; c++) bi[c] /= d;
    }
    for (int i = n - 1; i >= 0; i--) {
        double *bi = B + i * r;
        for (int p = i + 1; p < n; p++) {
            double l = L[p * n + i];
            const double *bp = B + p * r;
            for (int c = 0; c < r; c++) bi[c] -= l * bp[c];
        }
        double d = L[i * n + i];
        for (int c = 0; c < r; c++) bi[c] /= d;
    }
}

/* y = R^T x and y = R x for 3x3 row-major R */
static void rt_mul(const double *R, const double *x, double *y) {
    for (int i = 0; i < 3; i++) y[i] = R[i] * x[0] + R[3 + i] * x[1] + R[6 + i] * x[2];
}
static void r_mul(const double *R, const double *x, double *y) {
    for (int i = 0; i < 3; i++) y[i] = R[3 * i] * x[0] + R[3 * i + 1] * x[1] + R[3 * i + 2] * x[2];
}

/* Rotation matrix of a quaternion (w, x, y, z), normalized first (core.rotation). */
static void quat_to_mat(const double *q, double *R) {
    double n = 1.0 / sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    double w = q[0] * n, x = q[1] * n, y = q[2] * n, z = q[3] * n;
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - w * z); R[2] = 2 * (x * z + w * y);
    R[3] = 2 * (x * y + w * z); R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - w * x);
    R[6] = 2 * (x * z - w * y); R[7] = 2 * (y * z + w * x); R[8] = 1 - 2 * (x * x + y * y);
}

/* Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd), as
 * core.rotation.matrix_to_quat. */
static void mat_to_quat(const double *R, double *q) {
    double r00 = R[0], r01 = R[1], r02 = R[2], r10 = R[3], r11 = R[4], r12 = R[5];
    double r20 = R[6], r21 = R[7], r22 = R[8];
    double tr = r00 + r11 + r22, s;
    if (tr > 0.0) {
        s = 2.0 * sqrt(tr + 1.0);
        q[0] = 0.25 * s; q[1] = (r21 - r12) / s; q[2] = (r02 - r20) / s; q[3] = (r10 - r01) / s;
    } else if (r00 > r11 && r00 > r22) {
        s = 2.0 * sqrt(1.0 + r00 - r11 - r22);
        q[0] = (r21 - r12) / s; q[1] = 0.25 * s; q[2] = (r01 + r10) / s; q[3] = (r02 + r20) / s;
    } else if (r11 > r22) {
        s = 2.0 * sqrt(1.0 + r11 - r00 - r22);
        q[0] = (r02 - r20) / s; q[1] = (r01 + r10) / s; q[2] = 0.25 * s; q[3] = (r12 + r21) / s;
    } else {
        s = 2.0 * sqrt(1.0 + r22 - r00 - r11);
        q[0] = (r10 - r01) / s; q[1] = (r02 + r20) / s; q[2] = (r12 + r21) / s; q[3] = 0.25 * s;
    }
    double nrm = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (q[0] < 0.0) nrm = -nrm;
    for (int i = 0; i < 4; i++) q[i] /= nrm;
}

/* One impedance wrench (19)/(20), as core.impedance.impedance_wrenches. */
static void impedance(int world, const double *p, const double *pd, const double *v,
                      const double *vd, const double *R, const double *Rd, const double *w,
                      const double *wd, const double *Kp, const double *Dp, const double *S,
                      const double *Bp, double *out) {
    double dR[9], q[4], sev[3], tau_r[3], dx[3], dv[3], dw[3], ldw[3], tl[3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            dR[3 * i + j] = Rd[i] * R[j] + Rd[3 + i] * R[3 + j] + Rd[6 + i] * R[6 + j];
    mat_to_quat(dR, q);
    for (int i = 0; i < 3; i++) sev[i] = S[i] * q[1 + i];
    /* (46): tau_r = -2 (eta Sigma eps + eps x Sigma eps), in the desired frame */
    tau_r[0] = -2.0 * (q[0] * sev[0] + q[2] * sev[2] - q[3] * sev[1]);
    tau_r[1] = -2.0 * (q[0] * sev[1] + q[3] * sev[0] - q[1] * sev[2]);
    tau_r[2] = -2.0 * (q[0] * sev[2] + q[1] * sev[1] - q[2] * sev[0]);
    for (int i = 0; i < 3; i++) {
        dx[i] = p[i] - pd[i];
        dv[i] = v[i] - vd[i];
        dw[i] = w[i] - wd[i];
    }
    rt_mul(Rd, dw, ldw);
    for (int i = 0; i < 3; i++) tl[i] = Bp[i] * ldw[i] - tau_r[i];
    if (world) {
        for (int i = 0; i < 3; i++) out[i] = Kp[i] * dx[i] + Dp[i] * dv[i];
    } else {
        double ldx[3], ldv[3], fl[3];
        rt_mul(Rd, dx, ldx);
        rt_mul(Rd, dv, ldv);
        for (int i = 0; i < 3; i++) fl[i] = Kp[i] * ldx[i] + Dp[i] * ldv[i];
        r_mul(Rd, fl, out);
    }
    r_mul(Rd, tl, out + 3);
}

/* ------------------------------------------------------------------------ stages */

/* Stage 1: (10)-(12) from the plant's M_D and frame Jacobians (Drake's orders), as
 * robot.RobotModel.update; then F_c^imp (19) and F^d + F^imp (20).
 * Returns 1 when the reference has a nonzero velocity or acceleration (the caller then
 * computes the feed-forward of (25)/(35)), else 0. */
TB_HOT int tb_stage1(tb_ws *ws) {
    const int nv = ws->dim[NV], n = ws->dim[N], k = ws->dim[K], r0 = ws->dim[VS] + 3;
    const int *jv = ws->ibuf[JV];
    double **b = ws->buf;
    const double *MD = b[M_D], *JD = b[J_D], *v = b[V];
    const double mass = ws->scal[MASS];
    double *Jbc = b[J_BC], *J = b[JJ], *M = b[M22], *VWE = b[V_WE], *G = b[GG];

    /* The CoM Jacobian is the base's v rows of M_D over m; its joint columns J_bc. */
    for (int c = 0; c < 3; c++) {
        const double *row = MD + (r0 + c) * nv;
        double s = 0.0;
        for (int i = 0; i < nv; i++) s += row[i] * v[i];
        b[V_WC][c] = s / mass;
        for (int j = 0; j < n; j++) Jbc[c * n + j] = row[jv[j]] / mass;
    }
    /* (12): rows (v, w) per frame; J = J_q - J_v J_bc; twists V_WE = J_rows v. */
    for (int f = 0; f < k; f++) {
        for (int a = 0; a < 6; a++) {
            const double *Jr = JD + (6 * f + (a < 3 ? a + 3 : a - 3)) * nv;
            double s = 0.0;
            for (int i = 0; i < nv; i++) s += Jr[i] * v[i];
            VWE[6 * f + a] = s;
            double *Jo = J + (6 * f + a) * n;
            const double c0 = Jr[r0], c1 = Jr[r0 + 1], c2 = Jr[r0 + 2];
            for (int j = 0; j < n; j++)
                Jo[j] = Jr[jv[j]] - (c0 * Jbc[j] + c1 * Jbc[n + j] + c2 * Jbc[2 * n + j]);
        }
    }
    /* (11): M22 = T_q^T Mbar T_q with T_q = [-J_bc; 0; I]:
     * M_qq - J_bc^T P - M_qv J_bc, P = M_vq - M_vv J_bc. */
    double *P = b[WORK_NM]; /* 3 x n */
    for (int c = 0; c < 3; c++) {
        const double *row = MD + (r0 + c) * nv;
        for (int j = 0; j < n; j++)
            P[c * n + j] = row[jv[j]] - (row[r0] * Jbc[j] + row[r0 + 1] * Jbc[n + j] +
                                         row[r0 + 2] * Jbc[2 * n + j]);
    }
    for (int i = 0; i < n; i++) {
        const double *row = MD + jv[i] * nv;
        const double m0 = row[r0], m1 = row[r0 + 1], m2 = row[r0 + 2];
        const double j0 = Jbc[i], j1 = Jbc[n + i], j2 = Jbc[2 * n + i];
        for (int j = 0; j < n; j++)
            M[i * n + j] = row[jv[j]] - (j0 * P[j] + j1 * P[n + j] + j2 * P[2 * n + j]) -
                           (m0 * Jbc[j] + m1 * Jbc[n + j] + m2 * Jbc[2 * n + j]);
    }
    /* (7): the rotated grasp matrix G~ = [G~_1 ... G~_Psi], G~_i = [[I, 0], [r_ci^, I]]. */
    const int nx = 6 * k;
    memset(G, 0, sizeof(double) * 6 * nx);
    for (int f = 0; f < k; f++) {
        const double *pe = b[P_WE] + 3 * f, *pc = b[P_WC];
        double r[3] = {pe[0] - pc[0], pe[1] - pc[1], pe[2] - pc[2]};
        for (int a = 0; a < 6; a++) G[a * nx + 6 * f + a] = 1.0;
        G[3 * nx + 6 * f + 1] = -r[2];
        G[3 * nx + 6 * f + 2] = r[1];
        G[4 * nx + 6 * f + 0] = r[2];
        G[4 * nx + 6 * f + 2] = -r[0];
        G[5 * nx + 6 * f + 0] = -r[1];
        G[5 * nx + 6 * f + 1] = r[0];
    }
    /* (19): CoM translation in world axes, hip rotation about the desired hip frame. */
    const double *ref = b[REF];
    int moving = 0;
    for (int i = 3; i < 9; i++) moving |= ref[i] != 0.0;
    for (int i = 13; i < 19; i++) moving |= ref[i] != 0.0;
    quat_to_mat(ref + 9, b[R_C_DES]);
    impedance(1, b[P_WC], ref, b[V_WC], ref + 3, b[R_WB], b[R_C_DES], b[W_WB], ref + 13,
              b[K_C], b[D_C], b[L_C], b[B_C], b[F_C_IMP]);
    /* (20) for every end effector, plus F^d. */
    for (int f = 0; f < k; f++) {
        const double *re = ref + REF_EE0 + REF_EE * f;
        double *t = b[TARGETS] + 6 * f, *Rd = b[R_DES] + 9 * f;
        for (int i = 7; i < 19; i++) moving |= re[i] != 0.0;
        quat_to_mat(re + 3, Rd);
        impedance(0, b[P_WE] + 3 * f, re, VWE + 6 * f, re + 7, b[R_WE] + 9 * f, Rd,
                  VWE + 6 * f + 3, re + 10, b[KK] + 3 * f, b[DD] + 3 * f, b[LL] + 3 * f,
                  b[BB] + 3 * f, t);
        for (int a = 0; a < 6; a++) t[a] += re[19 + a];
    }
    return moving;
}

/* Stage 2: W_c (25), N tau_Null^imp (37)-(39), the QP (26)-(33) and its shifted form.
 * Returns 0, or -1 if M22 or Lambda is not positive definite (the caller then
 * uses the numpy path). */
TB_HOT int tb_stage2(tb_ws *ws) {
    const int n = ws->dim[N], k = ws->dim[K], nkeep = ws->dim[NKEEP];
    const int nx = 6 * k, m = 6 * k, nc = ROWS * k, nr = ws->dim[NROWS];
    const int *keep = ws->ibuf[KEEP];
    double **b = ws->buf;
    const double *G = b[GG], *J = b[JJ], *ff2 = b[FF2];
    double *Wc = b[W_C];
    const double rho = ws->scal[RHO];

    /* right side of (25): W_c = ff_1 + G~ ff_2 + (m g0, 0) - F_c^imp */
    for (int a = 0; a < 6; a++) {
        double s = 0.0;
        for (int i = 0; i < nx; i++) s += G[a * nx + i] * ff2[i];
        Wc[a] = b[FF1][a] + s + b[MG][a] - b[F_C_IMP][a];
    }

    /* (39) tau0 = -K (q - q0) - D qdot; (37)/(38) N tau0 = tau0 - J^T Lam^-1 J M^-1 tau0,
     * Lam = J M^-1 J^T + rho^2 I. */
    double *tau0 = b[WORK_N], *Y = b[WORK_NM], *L = b[WORK_MM], *tn = b[TAU_NULL];
    double *Lm = b[WORK_NN]; /* n x n Cholesky factor of M22 */
    for (int j = 0; j < n; j++)
        tau0[j] = -b[K_NULL][j] * (b[Q_J][j] - b[Q0][j]) - b[D_NULL][j] * b[V_J][j];
    memcpy(Lm, b[M22], sizeof(double) * n * n);
    if (chol(n, Lm)) return -1;
    /* With M22 = Lc Lc^T: Z = Lc^-1 [J^T, tau0] (n x (m + 1)); then
     * Lam = Z_J^T Z_J + rho^2 I and J M22^-1 tau0 = Z_J^T z_tau. */
    const int r = m + 1;
    for (int i = 0; i < n; i++) {
        for (int c = 0; c < m; c++) Y[i * r + c] = J[c * n + i];
        Y[i * r + m] = tau0[i];
    }
    for (int i = 0; i < n; i++) { /* forward substitution */
        double *yi = Y + i * r;
        for (int p = 0; p < i; p++) {
            const double l = Lm[i * n + p];
            const double *yp = Y + p * r;
            for (int c = 0; c < r; c++) yi[c] -= l * yp[c];
        }
        const double d = 1.0 / Lm[i * n + i];
        for (int c = 0; c < r; c++) yi[c] *= d;
    }
    double *z = b[WORK_M];
    for (int i = 0; i < m; i++) {
        for (int c = 0; c <= i; c++) L[i * m + c] = 0.0;
        z[i] = 0.0;
    }
    for (int j = 0; j < n; j++) {
        const double *yj = Y + j * r;
        for (int i = 0; i < m; i++) {
            const double yji = yj[i];
            double *Li = L + i * m;
            for (int c = 0; c <= i; c++) Li[c] += yji * yj[c];
            z[i] += yji * yj[m];
        }
    }
    for (int i = 0; i < m; i++) L[i * m + i] += rho * rho;
    if (chol(m, L)) return -1;
    chol_solve(m, L, 1, z);
    for (int j = 0; j < n; j++) {
        double s = 0.0;
        for (int i = 0; i < m; i++) s += J[i * n + j] * z[i];
        tn[j] = tau0[j] - s;
    }

    /* (26)-(29): H = G~^T Q_c G~ + blockdiag(R diag(qb + qi) R^T), symmetric;
     * g = -G~^T Q_c W_c - R (qb R^T F_bal + qi R^T F_int) per half. */
    double *H = b[HH], *g = b[G_LIN];
    const double *Qc = b[Q_C];
    for (int i = 0; i < nx; i++) {
        for (int j = i; j < nx; j++) {
            double s = 0.0;
            for (int a = 0; a < 6; a++) s += G[a * nx + i] * Qc[a] * G[a * nx + j];
            H[i * nx + j] = s;
        }
        double s = 0.0;
        for (int a = 0; a < 6; a++) s += G[a * nx + i] * Qc[a] * Wc[a];
        g[i] = -s;
    }
    for (int f = 0; f < k; f++) {
        const double *R = b[R_WE] + 9 * f;
        for (int h = 0; h < 2; h++) {
            const double *qb = b[QB] + 6 * f + 3 * h, *qi = b[QI] + 6 * f + 3 * h;
            const int o = 6 * f + 3 * h;
            for (int i = 0; i < 3; i++)
                for (int j = i; j < 3; j++) {
                    double s = 0.0;
                    for (int c = 0; c < 3; c++) s += R[3 * i + c] * (qb[c] + qi[c]) * R[3 * j + c];
                    H[(o + i) * nx + o + j] += s;
                }
            double lt[3], loc[3], wv[3];
            rt_mul(R, b[TARGETS] + o, lt); /* F_bal target = F_int target = F^d + F^imp */
            for (int c = 0; c < 3; c++) loc[c] = (qb[c] + qi[c]) * lt[c];
            r_mul(R, loc, wv);
            for (int c = 0; c < 3; c++) g[o + c] -= wv[c];
        }
    }
    for (int i = 0; i < nx; i++)
        for (int j = 0; j < i; j++) H[i * nx + j] = H[j * nx + i];

    /* (30)-(32): contact rows C blockdiag(R^T, R^T) F <= d (relaxed, ub_c);
     * (33): torque rows -tau_max - base <= -J^T F <= tau_max - base, base = J^T ff + off */
    double *A = b[AA], *lb = b[LB], *ub = b[UB];
    memset(A, 0, sizeof(double) * nr * nx);
    for (int f = 0; f < k; f++) {
        const double *R = b[R_WE] + 9 * f, *C = b[CC] + ROWS * 6 * f;
        for (int rr = 0; rr < ROWS; rr++) {
            double *Ar = A + (ROWS * f + rr) * nx + 6 * f;
            const double *Cr = C + 6 * rr;
            for (int c = 0; c < 3; c++) {
                Ar[c] = Cr[0] * R[3 * c] + Cr[1] * R[3 * c + 1] + Cr[2] * R[3 * c + 2];
                Ar[3 + c] = Cr[3] * R[3 * c] + Cr[4] * R[3 * c + 1] + Cr[5] * R[3 * c + 2];
            }
        }
    }
    for (int i = 0; i < nc; i++) {
        lb[i] = -INFINITY;
        ub[i] = b[UB_C][i];
    }
    for (int t = 0; t < nkeep; t++) {
        const int j = keep[t];
        double base = tn[j];
        for (int i = 0; i < nx; i++) base += J[i * n + j] * ff2[i];
        double *Ar = A + (nc + t) * nx;
        for (int i = 0; i < nx; i++) Ar[i] = -J[i * n + j];
        const double tm = b[TAU_MAX_ROWS][j];
        lb[nc + t] = -tm - base;
        ub[nc + t] = tm - base;
    }

    /* x_shift = G~^T (G~ G~^T)^-1 W_c; the QP in y = x - x_shift (QpData.shifted). */
    double GG6[36], w6[6];
    for (int a = 0; a < 6; a++)
        for (int c = 0; c < 6; c++) {
            double s = 0.0;
            for (int i = 0; i < nx; i++) s += G[a * nx + i] * G[c * nx + i];
            GG6[a * 6 + c] = s;
        }
    memcpy(w6, Wc, sizeof w6);
    if (chol(6, GG6)) return -1;
    chol_solve(6, GG6, 1, w6);
    double *xs = b[X_SHIFT], *gs = b[G_S], *lo = b[LO], *hi = b[HI];
    for (int i = 0; i < nx; i++) {
        double s = 0.0;
        for (int a = 0; a < 6; a++) s += G[a * nx + i] * w6[a];
        xs[i] = s;
    }
    for (int i = 0; i < nx; i++) {
        double s = g[i];
        for (int j = 0; j < nx; j++) s += H[i * nx + j] * xs[j];
        gs[i] = s;
    }
    for (int i = 0; i < nr; i++) {
        double s = 0.0;
        const double *Ar = A + i * nx;
        for (int j = 0; j < nx; j++) s += Ar[j] * xs[j];
        double l = lb[i] - s, u = ub[i] - s;
        lo[i] = isfinite(l) ? l : -BIG;
        hi[i] = isfinite(u) ? u : BIG;
    }
    return 0;
}

/* Post: (35)+(37) torques from F, the servo joints at 0, clamped to tau_max; the
 * residuals |G~ F - W_c| (29) and the interaction residual (28); F in local frames.
 * res = (|delta_c|, |delta_int|, number of clamped joints). */
TB_HOT int tb_post(tb_ws *ws) {
    const int n = ws->dim[N], k = ws->dim[K], nx = 6 * k;
    const int *servo = ws->ibuf[SERVO];
    double **b = ws->buf;
    const double *J = b[JJ], *F = b[FF], *ff2 = b[FF2], *tmax = b[TAU_MAX];
    double *tau = b[TAU], *e = b[WORK_M];
    for (int i = 0; i < nx; i++) e[i] = ff2[i] - F[i];
    int sat = 0;
    for (int j = 0; j < n; j++) {
        double s = b[TAU_NULL][j];
        for (int i = 0; i < nx; i++) s += J[i * n + j] * e[i];
        if (servo[j]) s = 0.0;
        double c = fmin(fmax(s, -tmax[j]), tmax[j]);
        if (fabs(c - s) > 1e-9) sat++;
        tau[j] = c;
    }
    const double *G = b[GG];
    double dc = 0.0;
    for (int a = 0; a < 6; a++) {
        double s = -b[W_C][a];
        for (int i = 0; i < nx; i++) s += G[a * nx + i] * F[i];
        dc += s * s;
    }
    double di = 0.0;
    for (int f = 0; f < k; f++) {
        const double *R = b[R_WE] + 9 * f;
        for (int h = 0; h < 2; h++) {
            const int o = 6 * f + 3 * h;
            double d[3], l[3];
            for (int c = 0; c < 3; c++) d[c] = F[o + c] - b[TARGETS][o + c];
            rt_mul(R, d, l);
            for (int c = 0; c < 3; c++) {
                double s = (1.0 - b[W][o + c]) * l[c];
                di += s * s;
            }
            rt_mul(R, F + o, b[F_LOCAL] + o);
        }
    }
    /* The sum over the frames of |p_WE - p_E^d|^2: it bounds each frame's drift. */
    double drift2 = 0.0;
    for (int f = 0; f < k; f++) {
        const double *pd = b[REF] + REF_EE0 + REF_EE * f;
        for (int c = 0; c < 3; c++) {
            const double d = b[P_WE][3 * f + c] - pd[c];
            drift2 += d * d;
        }
    }
    b[RES][0] = sqrt(dc);
    b[RES][1] = sqrt(di);
    b[RES][2] = (double)sat;
    b[RES][3] = drift2;
    return 0;
}

/* ------------------------------------------------------------- base estimation */

static void mat_mul(const double *A, const double *B, double *C) { /* C = A B, 3x3 */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

static void mat_mul_t(const double *A, const double *B, double *C) { /* C = A B^T */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = A[3 * i] * B[3 * j] + A[3 * i + 1] * B[3 * j + 1] + A[3 * i + 2] * B[3 * j + 2];
}

/* Rodrigues, as core.rotation.axis_angle_to_matrix. */
static void axis_angle(const double *a, double *R) {
    double ang = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    if (ang < 1e-14) {
        R[0] = 1.0; R[1] = -a[2]; R[2] = a[1];
        R[3] = a[2]; R[4] = 1.0; R[5] = -a[0];
        R[6] = -a[1]; R[7] = a[0]; R[8] = 1.0;
        return;
    }
    double x = a[0] / ang, y = a[1] / ang, z = a[2] / ang, s = sin(ang), c1 = 1.0 - cos(ang);
    R[0] = 1.0 - c1 * (y * y + z * z); R[1] = c1 * x * y - s * z; R[2] = c1 * x * z + s * y;
    R[3] = c1 * x * y + s * z; R[4] = 1.0 - c1 * (x * x + z * z); R[5] = c1 * y * z - s * x;
    R[6] = c1 * x * z - s * y; R[7] = c1 * y * z + s * x; R[8] = 1.0 - c1 * (x * x + y * y);
}

/* R = R_hor R_ver (section 4.2, note 3), as core.rotation.split_vertical_horizontal. */
static void split_vh(const double *R, double *R_ver, double *R_hor) {
    double z0 = R[2], z1 = R[5], c = R[8], s = sqrt(z0 * z0 + z1 * z1);
    if (s < 1e-12) {
        double d = c > 0 ? 1.0 : -1.0;
        memset(R_hor, 0, 9 * sizeof(double));
        R_hor[0] = 1.0; R_hor[4] = d; R_hor[8] = d;
    } else {
        double ang = atan2(s, c), a[3] = {-z1 / s * ang, z0 / s * ang, 0.0};
        axis_angle(a, R_hor);
    }
    double Ht[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) Ht[3 * i + j] = R_hor[3 * j + i];
    mat_mul(Ht, R, R_ver);
}

/* Weighted quaternion average (47), as core.rotation.quaternion_average: the
 * quaternions on the first weighted one's hemisphere, summed, normalized, w >= 0.
 * 0, or -1 when they cancel (the numpy path then raises). */
static int quat_average(int k, const double *q, const double *a, double *out) {
    int first = -1;
    for (int i = 0; i < k && first < 0; i++)
        if (a[i] > 0.0) first = i;
    if (first < 0) return -1;
    const double *r = q + 4 * first;
    double acc[4] = {0, 0, 0, 0};
    for (int i = 0; i < k; i++) {
        const double *qi = q + 4 * i;
        double sg = (qi[0] * r[0] + qi[1] * r[1] + qi[2] * r[2] + qi[3] * r[3]) >= 0.0 ? 1.0 : -1.0;
        for (int c = 0; c < 4; c++) acc[c] += a[i] * sg * qi[c];
    }
    double nrm = sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2] + acc[3] * acc[3]);
    if (nrm < 1e-12) return -1;
    if (acc[0] < 0.0) nrm = -nrm;
    for (int c = 0; c < 4; c++) out[c] = acc[c] / nrm;
    return 0;
}

/* The base state from leg kinematics and the IMU, section 4.2 (core.estimation.
 * estimate_base, with the IMU's frame taken to the base as BaseStateEstimator does).
 * Per end effector i (k of them): weight alpha_i, captured world pose R_WE, p_WE and,
 * from the joint kinematics, R_BE, p_BE, w_BE, v_BE (base frame). imu = (quat_WI, w_I)
 * with w_I in the IMU frame; R_BI the IMU's orientation in the base.
 * out = (quat_WB (4), p_WB (3), w_WB (3), v_WB (3), R_WB (9)). 0, or -1 when no weight is
 * positive or the orientations cancel. */
int tb_estimate(int k, double alpha_imu, const double *alpha, const double *R_WE,
                const double *p_WE, const double *R_BE, const double *p_BE,
                const double *w_BE, const double *v_BE, const double *imu,
                const double *R_BI, double *out) {
    double total = 0.0;
    for (int i = 0; i < k; i++) total += alpha[i] > 0.0 ? alpha[i] : 0.0;
    if (!(total > 0.0)) return -1;
    double a[64], q[4 * 64];
    if (k > 64) return -1;
    double aw[3] = {0, 0, 0}, ap[3] = {0, 0, 0}, apW[3] = {0, 0, 0}, av[3] = {0, 0, 0};
    for (int i = 0; i < k; i++) {
        a[i] = alpha[i] > 0.0 ? alpha[i] / total : 0.0;
        double Rk[9];
        mat_mul_t(R_WE + 9 * i, R_BE + 9 * i, Rk); /* R_WE R_BE^T */
        mat_to_quat(Rk, q + 4 * i);
        for (int c = 0; c < 3; c++) {
            aw[c] += a[i] * w_BE[3 * i + c];
            ap[c] += a[i] * p_BE[3 * i + c];
            apW[c] += a[i] * p_WE[3 * i + c];
            av[c] += a[i] * v_BE[3 * i + c];
        }
    }
    double qk[4], R_kin[9], Rv_kin[9], Rh_kin[9];
    if (quat_average(k, q, a, qk)) return -1;
    quat_to_mat(qk, R_kin);
    split_vh(R_kin, Rv_kin, Rh_kin);
    /* the IMU: R_WB = R_WI R_BI^T, w_WB = R_WI w_I */
    double R_WI[9], R_imu[9], w_imu[3], Rv_imu[9], Rh_imu[9];
    quat_to_mat(imu, R_WI);
    mat_mul_t(R_WI, R_BI, R_imu);
    r_mul(R_WI, imu + 4, w_imu);
    split_vh(R_imu, Rv_imu, Rh_imu);
    double qh[8], wh[2] = {alpha_imu, 1.0 - alpha_imu}, qhor[4], Rh[9];
    mat_to_quat(Rh_imu, qh);
    mat_to_quat(Rh_kin, qh + 4);
    if (quat_average(2, qh, wh, qhor)) return -1;
    quat_to_mat(qhor, Rh);
    double *Rb = out + 13;
    mat_mul(Rh, Rv_kin, Rb);
    double t[3], r[3], w[3], v[3];
    r_mul(Rb, aw, t);
    for (int c = 0; c < 3; c++) w[c] = alpha_imu * w_imu[c] - (1.0 - alpha_imu) * t[c];
    r_mul(Rb, ap, r);
    r_mul(Rb, av, t);
    v[0] = -(w[1] * r[2] - w[2] * r[1]) - t[0];
    v[1] = -(w[2] * r[0] - w[0] * r[2]) - t[1];
    v[2] = -(w[0] * r[1] - w[1] * r[0]) - t[2];
    mat_to_quat(Rb, out);
    for (int c = 0; c < 3; c++) {
        out[4 + c] = apW[c] - r[c];
        out[7 + c] = w[c];
        out[10 + c] = v[c];
    }
    return 0;
}

/* ------------------------------------------------------ joint-tree kinematics */

/* Per joint in tb_tree_kinematics' work: the child body's R (9), p, w, v (3 each) in B,
 * the joint frame's origin p_BF (3) and the joint axis a_B (3) in B (0 for a weld). */
#define TREE_STRIDE 24
#define TREE_P_BF 18
#define TREE_AXIS 21

static const double I3[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, Z3[3] = {0, 0, 0};

static void cross3(const double *a, const double *b, double *c) {
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* Body j (-1: the base) of the tree: its mass, its rotational inertia about its COM
 * expressed in B (Icm, 9) and its COM in B (r, 3), from inertia (10 per body, as for
 * tb_mass_matrix) and tb_tree_kinematics' work at the current q. */
static double body_inertia(int j, const double *inertia, const double *work, double *Icm,
                           double *r) {
    const double *in = inertia + 10 * (j + 1);
    const double *R = j < 0 ? I3 : work + TREE_STRIDE * j;
    const double *p = j < 0 ? Z3 : work + TREE_STRIDE * j + 9;
    const double m = in[0], *c = in + 1;
    const double cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
    double Ib[9] = {in[4], in[7], in[8], in[7], in[5], in[9], in[8], in[9], in[6]};
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) Ib[3 * a + b] -= m * ((a == b ? cc : 0.0) - c[a] * c[b]);
    double RI[9], cB[3];
    mat_mul(R, Ib, RI);
    mat_mul_t(RI, R, Icm);
    r_mul(R, c, cB);
    for (int a = 0; a < 3; a++) r[a] = p[a] + cB[a];
    return m;
}

/* Poses and velocities of k frames relative to a tree's root body B, expressed in B (the
 * estimator's leg kinematics: what Drake gives with B at the identity and at rest).
 * Joints in topological order, revolute or (qi < 0) welded; per joint j: parent[j], the
 * joint whose child body is j's parent body (-1: B); qi[j], vi[j], the entries of q and
 * qd; X_PF[j] (12: R row-major, then p), the joint's parent frame F in the parent body
 * (a weld's fixed X_FM folded in); X_MC[j] (12), the child body C in the joint's child
 * frame M; axis[j] (3), the unit axis in F (= M). Revolute: R_FM = rot(axis, q[qi]),
 * p_FM = 0. Frame i is fixed in the child body of joint body[i] at X_CE[i] (12).
 * work: TREE_STRIDE per joint (the layout above; tb_tree_world and tb_mass_matrix read
 * it). Out R_BE (k x 9), p_BE, w_BE, v_BE (k x 3). */
TB_HOT
void tb_tree_kinematics(int nj, const int *parent, const int *qi, const int *vi,
                        const double *X_PF, const double *X_MC, const double *axis,
                        const double *q, const double *qd, int k, const int *body,
                        const double *X_CE, double *work, double *R_BE, double *p_BE,
                        double *w_BE, double *v_BE) {
    for (int j = 0; j < nj; j++) {
        const int pj = parent[j];
        const double *P = pj < 0 ? NULL : work + TREE_STRIDE * pj;
        const double *Rp = P ? P : I3, *pp = P ? P + 9 : Z3;
        const double *wp = P ? P + 12 : Z3, *vp = P ? P + 15 : Z3;
        double *R = work + TREE_STRIDE * j, *p = R + 9, *w = R + 12, *v = R + 15;
        double *p_BF = R + TREE_P_BF, *a = R + TREE_AXIS;
        const double *XF = X_PF + 12 * j, *XM = X_MC + 12 * j;
        double R_BF[9], R_BM[9], t[3], aq = 0.0;
        a[0] = a[1] = a[2] = 0.0;
        mat_mul(Rp, XF, R_BF);
        r_mul(Rp, XF + 9, t);
        for (int c = 0; c < 3; c++) p_BF[c] = pp[c] + t[c];
        if (qi[j] >= 0) {
            double ax[3], R_FM[9];
            for (int c = 0; c < 3; c++) ax[c] = axis[3 * j + c] * q[qi[j]];
            axis_angle(ax, R_FM);
            mat_mul(R_BF, R_FM, R_BM);
            r_mul(R_BF, axis + 3 * j, a);
            aq = qd[vi[j]];
        } else {
            memcpy(R_BM, R_BF, sizeof R_BM);
        }
        mat_mul(R_BM, XM, R);
        r_mul(R_BM, XM + 9, t);
        for (int c = 0; c < 3; c++) p[c] = p_BF[c] + t[c];
        /* w_C = w_P + a qd; v_C = v_P + w_P x (p_C - p_P) + (a qd) x (p_C - p_F) */
        double d[3], e[3], u[3], wa[3];
        for (int c = 0; c < 3; c++) {
            d[c] = p[c] - pp[c];
            e[c] = p[c] - p_BF[c];
            wa[c] = a[c] * aq;
            w[c] = wp[c] + wa[c];
        }
        cross3(wp, d, t);
        cross3(wa, e, u);
        for (int c = 0; c < 3; c++) v[c] = vp[c] + t[c] + u[c];
    }
    for (int i = 0; i < k; i++) {
        const double *R = work + TREE_STRIDE * body[i], *p = R + 9, *w = R + 12, *v = R + 15;
        const double *XE = X_CE + 12 * i;
        double t[3], u[3];
        mat_mul(R, XE, R_BE + 9 * i);
        r_mul(R, XE + 9, t);
        for (int c = 0; c < 3; c++) p_BE[3 * i + c] = p[c] + t[c];
        cross3(w, t, u);
        for (int c = 0; c < 3; c++) {
            w_BE[3 * i + c] = w[c];
            v_BE[3 * i + c] = v[c] + u[c];
        }
    }
}

/* After tb_tree_kinematics (its work: the joint axes and origins in B; R_BE, p_BE): for the base pose base = (quat_WB
 * (w, x, y, z, normalized here), p_WB) its R_WB (9) and p_WB (3), the frames in world
 * and their spatial-velocity Jacobians with respect to v in Drake's layout (rows w, v
 * per frame; the base's w_WB, v_WB at columns vs..vs+5, expressed in world; joint j's
 * rate at column vcol[j]; nv columns, zero elsewhere).
 * Out R_WE (k x 9), p_WE (k x 3), J (6k x nv). */
void tb_tree_world(const int *parent, const int *qi, const int *vcol, const double *work,
                   int k, const int *body, const double *R_BE, const double *p_BE,
                   const double *base, double *R_WB, double *p_WB, int nv, int vs,
                   double *R_WE, double *p_WE, double *J) {
    quat_to_mat(base, R_WB);
    for (int c = 0; c < 3; c++) p_WB[c] = base[4 + c];
    memset(J, 0, sizeof(double) * 6 * k * nv);
    for (int i = 0; i < k; i++) {
        double r[3], *Ji = J + 6 * i * nv;
        mat_mul(R_WB, R_BE + 9 * i, R_WE + 9 * i);
        r_mul(R_WB, p_BE + 3 * i, r); /* p_WE - p_WB */
        for (int c = 0; c < 3; c++) p_WE[3 * i + c] = p_WB[c] + r[c];
        /* base: w_E = w_WB, v_E = v_WB + w_WB x r, i.e. -[r]x w_WB */
        for (int c = 0; c < 3; c++) {
            Ji[c * nv + vs + c] = 1.0;
            Ji[(3 + c) * nv + vs + 3 + c] = 1.0;
        }
        double *L = Ji + 3 * nv + vs;
        L[1] = r[2]; L[2] = -r[1];
        L[nv] = -r[2]; L[nv + 2] = r[0];
        L[2 * nv] = r[1]; L[2 * nv + 1] = -r[0];
        for (int j = body[i]; j >= 0; j = parent[j]) {
            if (qi[j] < 0) continue; /* welded */
            const double *aB = work + TREE_STRIDE * j + TREE_AXIS;
            const double *p_BF = work + TREE_STRIDE * j + TREE_P_BF;
            double d[3], lB[3], aW[3], lW[3];
            for (int c = 0; c < 3; c++) d[c] = p_BE[3 * i + c] - p_BF[c];
            cross3(aB, d, lB);
            r_mul(R_WB, aB, aW);
            r_mul(R_WB, lB, lW);
            for (int c = 0; c < 3; c++) {
                Ji[c * nv + vcol[j]] = aW[c];
                Ji[(3 + c) * nv + vcol[j]] = lW[c];
            }
        }
    }
}

/* The CoM of the bodies moving with the floating base, from the mass matrix: with v's
 * base block (w_WB, v_WB) in world, M's (v_WB, w_WB) block is -m [p_WC - p_WB]x, m its
 * (v_WB, v_WB) diagonal. p_WC (3). */
void tb_com_from_mass_matrix(int nv, int vs, const double *M, const double *p_WB,
                             double *p_WC) {
    const double *Mv = M + (vs + 3) * nv + vs; /* row v_x, column w_x */
    const double m = (Mv[3] + Mv[nv + 4] + Mv[2 * nv + 5]) / 3.0;
    p_WC[0] = p_WB[0] + 0.5 * (Mv[nv + 2] - Mv[2 * nv + 1]) / m;
    p_WC[1] = p_WB[1] + 0.5 * (Mv[2 * nv] - Mv[2]) / m;
    p_WC[2] = p_WB[2] + 0.5 * (Mv[1] - Mv[nv]) / m;
}

/* The mass matrix of a floating-base tree by the composite-rigid-body algorithm, every
 * spatial quantity about the base origin Bo in the base frame B, then the base's rows
 * and columns rotated to world (Drake's v: w_WB, v_WB in world at vs..vs+5, joint j's
 * rate at column vcol[j]). work: tb_tree_kinematics' work for these joints (the child
 * bodies' poses in B, the joint frames' origins and axes in B) at the current q; cwork: 13 per
 * joint + 13. inertia (nj + 1) x 10: the base body's, then each joint's child body's
 * (mass, its COM in the body frame (3), its rotational inertia about the body origin
 * in the body frame: xx, yy, zz, xy, xz, yz). reflected (nj): added on the diagonal
 * (actuators' reflected inertia). base = (quat_WB (w, x, y, z), p_WB). M: nv x nv. */
TB_HOT
void tb_mass_matrix(int nj, const int *parent, const int *qi, const int *vcol,
                    const double *work, const double *inertia,
                    const double *reflected, const double *base, int nv, int vs,
                    double *cwork, double *M) {
    /* Composite inertias (mass m, first moment h = m p_BoCm, rotational inertia about Bo
     * I (9)), own body first: I_Bo = R I_cm R^T + m (|r|^2 1 - r r^T), r = p + R c. */
    for (int j = -1; j < nj; j++) {
        double *C = cwork + 13 * (j + 1);
        double Icm[9], r[3];
        const double m = body_inertia(j, inertia, work, Icm, r);
        const double rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
        C[0] = m;
        for (int a = 0; a < 3; a++) C[1 + a] = m * r[a];
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++)
                C[4 + 3 * a + b] = Icm[3 * a + b] + m * ((a == b ? rr : 0.0) - r[a] * r[b]);
    }
    for (int j = nj - 1; j >= 0; j--) { /* children into parents */
        double *to = cwork + 13 * (parent[j] + 1);
        const double *from = cwork + 13 * (j + 1);
        for (int e = 0; e < 13; e++) to[e] += from[e];
    }
    memset(M, 0, sizeof(double) * nv * nv);
    double Rw[9];
    quat_to_mat(base, Rw);
    /* the base block: [[I, [h]x], [-[h]x, m 1]], rotated to world */
    const double *Cb = cwork;
    double hW[3], IW[9], RI[9];
    r_mul(Rw, Cb + 1, hW);
    mat_mul(Rw, Cb + 4, RI);
    mat_mul_t(RI, Rw, IW);
    for (int a = 0; a < 3; a++) {
        for (int b = 0; b < 3; b++) M[(vs + a) * nv + vs + b] = IW[3 * a + b];
        M[(vs + 3 + a) * nv + vs + 3 + a] = Cb[0];
    }
    const double hx[9] = {0, -hW[2], hW[1], hW[2], 0, -hW[0], -hW[1], hW[0], 0};
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            M[(vs + a) * nv + vs + 3 + b] = hx[3 * a + b];  /* [h]x */
            M[(vs + 3 + a) * nv + vs + b] = -hx[3 * a + b]; /* -[h]x */
        }
    for (int i = 0; i < nj; i++) {
        if (qi[i] < 0) continue;
        const double *C = cwork + 13 * (i + 1), *Wi = work + TREE_STRIDE * i;
        const double *p_BF = Wi + TREE_P_BF, *a = Wi + TREE_AXIS;
        double bv[3], F[6], t[3];
        cross3(p_BF, a, bv); /* S_i = (a, p_BF x a) about Bo */
        r_mul(C + 4, a, F);
        cross3(C + 1, bv, t);
        for (int e = 0; e < 3; e++) F[e] += t[e];
        cross3(C + 1, a, t);
        for (int e = 0; e < 3; e++) F[3 + e] = C[0] * bv[e] - t[e];
        const int ci = vcol[i];
        double Fw[6];
        r_mul(Rw, F, Fw);
        r_mul(Rw, F + 3, Fw + 3);
        for (int e = 0; e < 6; e++) {
            M[(vs + e) * nv + ci] = Fw[e];
            M[ci * nv + vs + e] = Fw[e];
        }
        M[ci * nv + ci] = F[0] * a[0] + F[1] * a[1] + F[2] * a[2] +
                          F[3] * bv[0] + F[4] * bv[1] + F[5] * bv[2] + reflected[i];
        for (int k = parent[i]; k >= 0; k = parent[k]) {
            if (qi[k] < 0) continue;
            const double *Wk = work + TREE_STRIDE * k;
            const double *pk = Wk + TREE_P_BF, *ak = Wk + TREE_AXIS;
            double bk[3];
            cross3(pk, ak, bk);
            const double mik = F[0] * ak[0] + F[1] * ak[1] + F[2] * ak[2] +
                               F[3] * bk[0] + F[4] * bk[1] + F[5] * bk[2];
            M[ci * nv + vcol[k]] = mik;
            M[vcol[k] * nv + ci] = mik;
        }
    }
}

/* ------------------------------------------------- damped pseudo-inverse (36) */

/* Factor the damped Gram matrix of J (m x n): L L^T = J J^T + rho^2 I (m <= n) or
 * J^T J + rho^2 I (m > n), as core.torque.damped_pinv's two forms. 0, or -1 if it is
 * not positive definite. */
int tb_pinv_factor(int m, int n, const double *J, double rho, double *L) {
    const int wide = m <= n, s = wide ? m : n;
    for (int i = 0; i < s; i++)
        for (int j = 0; j <= i; j++) {
            double acc = 0.0;
            if (wide) {
                const double *a = J + i * n, *b = J + j * n;
                for (int c = 0; c < n; c++) acc += a[c] * b[c];
            } else {
                for (int r = 0; r < m; r++) acc += J[r * n + i] * J[r * n + j];
            }
            L[i * s + j] = acc + (i == j ? rho * rho : 0.0);
        }
    return chol(s, L);
}

/* out (n) = J^+ y (y: m), J^+ = J^T (J J^T + rho^2 I)^-1 or (J^T J + rho^2 I)^-1 J^T;
 * work: max(m, n). */
void tb_pinv_apply(int m, int n, const double *J, const double *L, const double *y,
                   double *out, double *work) {
    if (m <= n) {
        memcpy(work, y, sizeof(double) * m);
        chol_solve(m, L, 1, work);
        for (int c = 0; c < n; c++) out[c] = 0.0;
        for (int r = 0; r < m; r++)
            for (int c = 0; c < n; c++) out[c] += J[r * n + c] * work[r];
    } else {
        for (int c = 0; c < n; c++) out[c] = 0.0;
        for (int r = 0; r < m; r++)
            for (int c = 0; c < n; c++) out[c] += J[r * n + c] * y[r];
        chol_solve(n, L, 1, out);
    }
}

/* out (m) = (J^+)^T g (g: n); work: max(m, n). */
void tb_pinv_apply_t(int m, int n, const double *J, const double *L, const double *g,
                     double *out, double *work) {
    if (m <= n) {
        for (int r = 0; r < m; r++) {
            double acc = 0.0;
            for (int c = 0; c < n; c++) acc += J[r * n + c] * g[c];
            out[r] = acc;
        }
        chol_solve(m, L, 1, out);
    } else {
        memcpy(work, g, sizeof(double) * n);
        chol_solve(n, L, 1, work);
        for (int r = 0; r < m; r++) {
            double acc = 0.0;
            for (int c = 0; c < n; c++) acc += J[r * n + c] * work[c];
            out[r] = acc;
        }
    }
}

/* ------------------------------------------------ dense QP: dual active set (G-I) */

/* min 1/2 x^T H x + g^T x  s.t.  lo_i <= a_i^T x <= hi_i (i < m; |bound| >= 1e29: none),
 * by the dual active-set method of Goldfarb and Idnani (Math. Programming 27, 1983):
 * from the unconstrained minimum, add the most violated constraint; step in the primal
 * and dual spaces, dropping active constraints whose multiplier reaches zero, until it
 * is satisfied; stop when none is violated (by more than tol (1 + |bound|)). Kept in
 * the factors J = L^-T Q and R (J^T N_active = [R; 0], H = L L^T), updated by Givens
 * rotations. H n x n row-major SPD, A m x n row-major. Work: 3 n^2 + 5 n + 1
 * doubles, n + 1 ints (the active set; with the violated constraint's multiplier, n + 1
 * multipliers). Returns 0 optimal, 1 infeasible, 2 iteration limit, 3 H not positive
 * definite; *iters = constraints added or dropped. */
int tb_qp_work_size(int n) { return 3 * n * n + 5 * n + 1; }

static int qp_violation(int m, int n, const double *A, const double *lo, const double *hi,
                        const double *x, const int *active, int q, double tol, double *s_p) {
    int p = -1;
    double worst = 0.0;
    for (int i = 0; i < m; i++) {
        const double *a = A + i * n;
        double ax = 0.0;
        for (int k = 0; k < n; k++) ax += a[k] * x[k];
        for (int side = 0; side < 2; side++) {
            const double b = side ? hi[i] : lo[i];
            if (fabs(b) >= 1e29) continue;
            const int c = 2 * i + side;
            int on = 0;
            for (int j = 0; j < q; j++)
                if (active[j] == c) { on = 1; break; }
            if (on) continue;
            const double s = side ? b - ax : ax - b; /* >= 0 when satisfied */
            const double v = s / (1.0 + fabs(b));
            if (v < -tol && v < worst) { worst = v; p = c; *s_p = s; }
        }
    }
    return p;
}

static void givens_cols(int n, double *J, int j0, int j1, double c, double s) {
    for (int r = 0; r < n; r++) {
        const double t0 = J[r * n + j0], t1 = J[r * n + j1];
        J[r * n + j0] = c * t0 + s * t1;
        J[r * n + j1] = -s * t0 + c * t1;
    }
}

static int tb_qp_solve(int n, int m, const double *H, const double *g, const double *A,
                       const double *lo, const double *hi, double tol, int max_iter,
                       double *x, double *work, int *active, int *iters) {
    double *L = work, *J = L + n * n, *R = J + n * n;
    double *d = R + n * n, *z = d + n, *r = z + n, *np_ = r + n, *u = np_ + n; /* u: n + 1 */
    *iters = 0;
    memcpy(L, H, sizeof(double) * n * n);
    if (chol(n, L) != 0) return 3;
    /* x = -H^-1 g, the unconstrained minimum */
    for (int i = 0; i < n; i++) x[i] = -g[i];
    chol_solve(n, L, 1, x);
    int q = 0, polished = 0;
    double s_p = 0.0;
    for (int it = 0; it < max_iter; it++) {
        const int p = qp_violation(m, n, A, lo, hi, x, active, q, tol, &s_p);
        if (p < 0 && (q == 0 || polished)) return 0;
        if (p < 0) {
            /* x was reached by steps x += t z: recompute it (and the multipliers) from
             * the final active set, x = J1 R^-T b - J2 J2^T g (the equality-constrained
             * minimum, J^T N = [R; 0]), against the drift of an ill-conditioned H;
             * then check the constraints again. */
            polished = 1;
            for (int j = 0; j < n; j++) {
                double t = 0.0;
                for (int k = 0; k < n; k++) t += J[k * n + j] * g[k];
                d[j] = t; /* J^T g */
            }
            for (int j = 0; j < q; j++) { /* r = R^-T b (forward substitution) */
                const int c = active[j], row = c >> 1;
                double t = (c & 1) ? -hi[row] : lo[row];
                for (int k = 0; k < j; k++) t -= R[k * n + j] * r[k];
                r[j] = t / R[j * n + j];
            }
            for (int k = 0; k < n; k++) {
                double t = 0.0;
                for (int j = 0; j < q; j++) t += J[k * n + j] * r[j];
                for (int j = q; j < n; j++) t -= J[k * n + j] * d[j];
                x[k] = t;
            }
            for (int j = q - 1; j >= 0; j--) { /* u = R^-1 (r + (J^T g)[0:q]) */
                double t = r[j] + d[j];
                for (int k = j + 1; k < q; k++) t -= R[j * n + k] * u[k];
                u[j] = t / R[j * n + j];
            }
            continue;
        }
        if (it == 0) {
            /* J = L^-T (upper triangular): J[j][i] = (L^-1)[i][j], column j of L^-1 by
             * forward substitution on e_j. Only needed once a constraint is violated. */
            memset(J, 0, sizeof(double) * n * n);
            for (int j = 0; j < n; j++) {
                for (int i = j; i < n; i++) {
                    double t = (i == j) ? 1.0 : 0.0;
                    for (int k = j; k < i; k++) t -= L[i * n + k] * J[j * n + k];
                    J[j * n + i] = t / L[i * n + i];
                }
            }
        }
        const int row = p >> 1;
        const double sgn = (p & 1) ? -1.0 : 1.0;
        for (int k = 0; k < n; k++) np_[k] = sgn * A[row * n + k];
        u[q] = 0.0;
        for (;;) {
            if (++*iters > max_iter) return 2;
            double dd = 0.0;
            for (int j = 0; j < n; j++) {
                double t = 0.0;
                for (int k = 0; k < n; k++) t += J[k * n + j] * np_[k];
                d[j] = t;
                dd += t * t;
            }
            double zz = 0.0;
            for (int k = 0; k < n; k++) {
                double t = 0.0;
                for (int j = q; j < n; j++) t += J[k * n + j] * d[j];
                z[k] = t;
                zz += t * np_[k];
            }
            for (int j = q - 1; j >= 0; j--) { /* R r = d[0:q] */
                double t = d[j];
                for (int k = j + 1; k < q; k++) t -= R[j * n + k] * r[k];
                r[j] = t / R[j * n + j];
            }
            double t1 = INFINITY;
            int l = -1;
            for (int j = 0; j < q; j++)
                if (r[j] > 0.0 && u[j] / r[j] < t1) { t1 = u[j] / r[j]; l = j; }
            const int dependent = !(zz > 1e-12 * dd);
            const double t2 = dependent ? INFINITY : -s_p / zz;
            const double t = t1 < t2 ? t1 : t2;
            if (!isfinite(t)) return 1; /* no step in either space: infeasible */
            if (!dependent) {
                for (int k = 0; k < n; k++) x[k] += t * z[k];
                s_p += t * zz;
            }
            for (int j = 0; j < q; j++) u[j] -= t * r[j];
            u[q] += t;
            if (!dependent && t2 <= t1) { /* full step: p joins the active set */
                for (int j = n - 1; j > q; j--) {
                    const double h = hypot(d[j - 1], d[j]);
                    if (h == 0.0) continue;
                    const double c = d[j - 1] / h, s = d[j] / h;
                    givens_cols(n, J, j - 1, j, c, s);
                    d[j - 1] = h;
                    d[j] = 0.0;
                }
                for (int j = 0; j <= q; j++) R[j * n + q] = d[j];
                active[q] = p;
                q++;
                break;
            }
            /* partial (or dual) step: constraint l leaves; u_p moves down with it */
            for (int j = l; j < q - 1; j++) {
                active[j] = active[j + 1];
                for (int k = 0; k <= j + 1; k++) R[k * n + j] = R[k * n + j + 1];
            }
            for (int j = l; j < q; j++) u[j] = u[j + 1];
            q--;
            for (int j = l; j < q; j++) { /* R upper Hessenberg in columns l..q-1 */
                const double a = R[j * n + j], b = R[(j + 1) * n + j];
                const double h = hypot(a, b);
                if (h == 0.0) continue;
                const double c = a / h, s = b / h;
                for (int k = j; k < q; k++) {
                    const double t0 = R[j * n + k], tt = R[(j + 1) * n + k];
                    R[j * n + k] = c * t0 + s * tt;
                    R[(j + 1) * n + k] = -s * t0 + c * tt;
                }
                R[(j + 1) * n + j] = 0.0;
                givens_cols(n, J, j, j + 1, c, s);
            }
        }
    }
    return 2;
}

/* tb_qp_solve with its arguments in one struct (one pointer to pass per call). */
typedef struct {
    int n, m, max_iter, status, iters;
    double tol;
    const double *H, *g, *A, *lo, *hi;
    double *x, *work;
    int *active;
} tb_qp_args;

int tb_qp_args_size(void) { return (int)sizeof(tb_qp_args); }

TB_HOT int tb_qp_solve_args(tb_qp_args *a) {
    a->status = tb_qp_solve(a->n, a->m, a->H, a->g, a->A, a->lo, a->hi, a->tol, a->max_iter,
                            a->x, a->work, a->active, &a->iters);
    return a->status;
}

/* The velocity-product terms of the floating-base tree at generalized velocity v
 * (Drake's layout, nv entries: w_WB, v_WB in world at vs..vs+5, joint j's rate at
 * vcol[j]), after tb_tree_kinematics (its work at q) and for the base pose base =
 * (quat_WB, p_WB): b = C(q, v) v (nv; Drake's CalcBiasTerm: inverse dynamics with
 * vdot = 0, without gravity or other forces), and, when A is not NULL, the bias spatial
 * acceleration Jdot v of each of the k frames (k x 6: alpha_WF then a_WFo, in world;
 * Drake's CalcBiasSpatialAcceleration). p_BE: the frames' origins in B
 * (tb_tree_kinematics). inertia: as for tb_mass_matrix. bwork: 21 per joint + 21.
 * Newton-Euler in world: forward, each body's angular velocity and bias acceleration
 * and the velocity and bias acceleration of its joint's origin (for the base, its
 * origin); backward, each body's m a_cm and I_cm alpha + w x I_cm w summed into the
 * subtrees, projected on the joint axes about the joint origins. */
TB_HOT
void tb_bias(int nj, const int *parent, const int *qi, const int *vcol, const double *work,
             const double *inertia, const double *base, int nv, int vs, const double *v,
             int k, const int *body, const double *p_BE, double *bwork, double *b,
             double *A) {
    /* per body (base first): w, alpha, o, v_o, a_o, F, N (about the world origin) */
    enum { BW = 0, BAL = 3, BO = 6, BV = 9, BA = 12, BF = 15, BN = 18, BSTRIDE = 21 };
    double Rw[9];
    quat_to_mat(base, Rw);
    const double *p_WB = base + 4;
    double *B0 = bwork;
    for (int c = 0; c < 3; c++) {
        B0[BW + c] = v[vs + c];
        B0[BAL + c] = 0.0;
        B0[BO + c] = p_WB[c];
        B0[BV + c] = v[vs + 3 + c];
        B0[BA + c] = 0.0;
    }
    for (int j = -1; j < nj; j++) {
        double *Bj = bwork + BSTRIDE * (j + 1);
        if (j >= 0) {
            const double *Wj = work + TREE_STRIDE * j;
            const double *Bp = bwork + BSTRIDE * (parent[j] + 1);
            double o[3], a[3], r[3], t[3], u[3], wr[3];
            r_mul(Rw, Wj + TREE_P_BF, o);
            r_mul(Rw, Wj + TREE_AXIS, a);
            const double qd = qi[j] >= 0 ? v[vcol[j]] : 0.0;
            for (int c = 0; c < 3; c++) {
                o[c] += p_WB[c];
                r[c] = o[c] - Bp[BO + c];
                wr[c] = a[c] * qd;
            }
            cross3(Bp + BW, r, t); /* w_P x r */
            cross3(Bp + BW, t, u); /* w_P x (w_P x r) */
            double ar[3];
            cross3(Bp + BAL, r, ar);
            double wx[3];
            cross3(Bp + BW, wr, wx);
            for (int c = 0; c < 3; c++) {
                Bj[BO + c] = o[c];
                Bj[BV + c] = Bp[BV + c] + t[c];
                Bj[BA + c] = Bp[BA + c] + ar[c] + u[c];
                Bj[BW + c] = Bp[BW + c] + wr[c];
                Bj[BAL + c] = Bp[BAL + c] + wx[c];
            }
        }
        /* the body's m a_cm and moment about the world origin (its inertia about the
         * COM and the COM rotated from B to world) */
        double IcB[9], pc[3], RI[9], IcW[9], cW[3];
        const double m = body_inertia(j, inertia, work, IcB, pc);
        mat_mul(Rw, IcB, RI);
        mat_mul_t(RI, Rw, IcW);
        r_mul(Rw, pc, cW);
        double d[3], t[3], u[3], al[3], Iw[3], Ia[3], wI[3];
        for (int c = 0; c < 3; c++) {
            cW[c] += p_WB[c];
            d[c] = cW[c] - Bj[BO + c];
        }
        cross3(Bj + BAL, d, al);
        cross3(Bj + BW, d, t);
        cross3(Bj + BW, t, u);
        r_mul(IcW, Bj + BW, Iw);
        r_mul(IcW, Bj + BAL, Ia);
        cross3(Bj + BW, Iw, wI);
        for (int c = 0; c < 3; c++) Bj[BF + c] = m * (Bj[BA + c] + al[c] + u[c]);
        cross3(cW, Bj + BF, t);
        for (int c = 0; c < 3; c++) Bj[BN + c] = Ia[c] + wI[c] + t[c];
    }
    if (A != NULL) {
        for (int i = 0; i < k; i++) {
            const double *Bb = bwork + BSTRIDE * (body[i] + 1);
            double pF[3], d[3], t[3], u[3], al[3];
            r_mul(Rw, p_BE + 3 * i, pF);
            for (int c = 0; c < 3; c++) d[c] = pF[c] + p_WB[c] - Bb[BO + c];
            cross3(Bb + BAL, d, al);
            cross3(Bb + BW, d, t);
            cross3(Bb + BW, t, u);
            for (int c = 0; c < 3; c++) {
                A[6 * i + c] = Bb[BAL + c];
                A[6 * i + 3 + c] = Bb[BA + c] + al[c] + u[c];
            }
        }
    }
    memset(b, 0, sizeof(double) * nv);
    for (int j = nj - 1; j >= 0; j--) { /* subtrees into parents; joint torques */
        double *Bj = bwork + BSTRIDE * (j + 1), *Bp = bwork + BSTRIDE * (parent[j] + 1);
        if (qi[j] >= 0) {
            double a[3], t[3];
            r_mul(Rw, work + TREE_STRIDE * j + TREE_AXIS, a);
            cross3(Bj + BO, Bj + BF, t); /* the moment about the joint origin */
            double s = 0.0;
            for (int c = 0; c < 3; c++) s += a[c] * (Bj[BN + c] - t[c]);
            b[vcol[j]] = s;
        }
        for (int c = 0; c < 3; c++) {
            Bp[BF + c] += Bj[BF + c];
            Bp[BN + c] += Bj[BN + c];
        }
    }
    double t[3];
    cross3(p_WB, B0 + BF, t);
    for (int c = 0; c < 3; c++) {
        b[vs + c] = B0[BN + c] - t[c]; /* about the base origin */
        b[vs + 3 + c] = B0[BF + c];
    }
}

/* ------------------------------------------------------------------ programs */
/* A program: a sequence of the calls above and of copies between buffers, run by one
 * call from Python (a crossing from Python costs more than most of these steps). An
 * op's arguments are positional: i[] the ints, d[] the doubles, p[] the pointers, each
 * in the order of the parameters of the function it calls (run_op). */
enum {
    OP_COPY,       /* i0 n; p0 src, p1 dst: dst[j] = src[j] */
    OP_GATHER,     /* i0 n; p0 idx (int), p1 src, p2 dst: dst[j] = src[idx[j]] */
    OP_SCATTER,    /* i0 n; p0 idx (int), p1 src, p2 dst: dst[idx[j]] = src[j] */
    OP_MUL,        /* i0 n; p0 a, p1 b, p2 dst: dst[j] = a[j] b[j] */
    OP_ADD_FINITE, /* i0 n; p0 a, p1 b, p2 dst: dst = a + b; 1 if an entry is not finite */
    OP_TREE,       /* tb_tree_kinematics: i0 nj, i1 k; p0..p14 */
    OP_WORLD,      /* tb_tree_world: i0 k, i1 nv, i2 vs; p0..p12 */
    OP_COM,        /* tb_com_from_mass_matrix: i0 nv, i1 vs; p0 M, p1 p_WB, p2 p_WC */
    OP_MASS,       /* tb_mass_matrix: i0 nj, i1 nv, i2 vs; p0..p8 */
    OP_STAGE1,     /* p0 tb_ws */
    OP_STAGE2,     /* p0 tb_ws */
    OP_POST,       /* p0 tb_ws */
    OP_QP,         /* p0 tb_qp_args */
    OP_ESTIMATE,   /* tb_estimate: i0 k; d0 alpha_imu; p0..p9 */
    OP_FINITE,     /* i0 n; p0 a: 1 if an entry of a is not finite */
    NOPS
};

typedef struct {
    int op, stop; /* stop: end the program when this op returns nonzero */
    int i[4];
    double d[2];
    void *p[16];
} tb_op;

int tb_op_size(void) { return (int)sizeof(tb_op); }

static int run_op(const tb_op *o) {
    void *const *p = o->p;
    const int *i = o->i;
    switch (o->op) {
    case OP_COPY:
        memcpy(p[1], p[0], sizeof(double) * (size_t)i[0]);
        return 0;
    case OP_GATHER: {
        const int *idx = p[0];
        const double *src = p[1];
        double *dst = p[2];
        for (int j = 0; j < i[0]; j++) dst[j] = src[idx[j]];
        return 0;
    }
    case OP_SCATTER: {
        const int *idx = p[0];
        const double *src = p[1];
        double *dst = p[2];
        for (int j = 0; j < i[0]; j++) dst[idx[j]] = src[j];
        return 0;
    }
    case OP_MUL: {
        const double *a = p[0], *b = p[1];
        double *dst = p[2];
        for (int j = 0; j < i[0]; j++) dst[j] = a[j] * b[j];
        return 0;
    }
    case OP_ADD_FINITE: {
        const double *a = p[0], *b = p[1];
        double *dst = p[2];
        int bad = 0;
        for (int j = 0; j < i[0]; j++) {
            dst[j] = a[j] + b[j];
            if (!isfinite(dst[j])) bad = 1;
        }
        return bad;
    }
    case OP_TREE:
        tb_tree_kinematics(i[0], p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], i[1], p[8],
                           p[9], p[10], p[11], p[12], p[13], p[14]);
        return 0;
    case OP_WORLD:
        tb_tree_world(p[0], p[1], p[2], p[3], i[0], p[4], p[5], p[6], p[7], p[8], p[9], i[1],
                      i[2], p[10], p[11], p[12]);
        return 0;
    case OP_COM:
        tb_com_from_mass_matrix(i[0], i[1], p[0], p[1], p[2]);
        return 0;
    case OP_MASS:
        tb_mass_matrix(i[0], p[0], p[1], p[2], p[3], p[4], p[5], p[6], i[1], i[2], p[7], p[8]);
        return 0;
    case OP_STAGE1:
        return tb_stage1(p[0]);
    case OP_STAGE2:
        return tb_stage2(p[0]);
    case OP_POST:
        return tb_post(p[0]);
    case OP_QP:
        return tb_qp_solve_args(p[0]);
    case OP_ESTIMATE:
        return tb_estimate(i[0], o->d[0], p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7],
                           p[8], p[9]);
    case OP_FINITE: {
        const double *a = p[0];
        for (int j = 0; j < i[0]; j++)
            if (!isfinite(a[j])) return 1;
        return 0;
    }
    default:
        return -100;
    }
}

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Run ops[0..n): each one's return value into status[k], its wall time [s] into
 * seconds[k]. Stops after an op flagged stop returns nonzero, and returns its index;
 * n when every op ran. */
int tb_run(const tb_op *ops, int n, int *status, double *seconds) {
    double t = now_s();
    for (int k = 0; k < n; k++) {
        status[k] = run_op(ops + k);
        const double t1 = now_s();
        seconds[k] = t1 - t;
        t = t1;
        if (status[k] != 0 && ops[k].stop) return k;
    }
    return n;
}

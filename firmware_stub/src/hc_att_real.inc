/*
 * hc_att_real.inc: the attitude update in a floating-point type, included by
 * hc_attitude.c once per type with T (the type), ST (the state member of
 * hc_att_t), FN(name) (a suffixed name) and FSIN, FSQRT (the type's functions) defined. See hc_attitude.h.
 */

static void FN(cross)(T out[3], const T a[3], const T b[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* c <- c + c * p (all 3x3 row-major). */
static void FN(mul_add)(T c[9], const T p[9])
{
    T t[9];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            t[3 * i + j] = c[3 * i] * p[j] + c[3 * i + 1] * p[3 + j] + c[3 * i + 2] * p[6 + j];
        }
    }
    for (int k = 0; k < 9; k++) {
        c[k] += t[k];
    }
}

/* P = Phi - I = S W + Q W^2 for the rotation vector phi. */
static void FN(phi_minus_i)(T p[9], const T phi[3], uint8_t algorithm)
{
    const T x = phi[0], y = phi[1], z = phi[2];
    const T w[9] = {(T)0, -z, y, z, (T)0, -x, -y, x, (T)0};
    const T xx = x * x, yy = y * y, zz = z * z;
    const T w2[9] = {-(yy + zz), x * y, x * z, x * y, -(xx + zz), y * z, x * z, y * z, -(xx + yy)};
    T s = (T)1, q = (T)0.5;
    if (algorithm == HC_ALG_FIRST_ORDER) {
        q = (T)0;
    } else if (algorithm == HC_ALG_EXACT || algorithm == HC_ALG_CONING_1_12 ||
               algorithm == HC_ALG_CONING_TWO_PREVIOUS) {
        const T b2 = xx + yy + zz;
        if (b2 < (T)1e-3) { /* series to b^6: error below b^8 / 362880 */
            s = (T)1 - b2 / (T)6 * ((T)1 - b2 / (T)20 * ((T)1 - b2 / (T)42));
            q = (T)0.5 - b2 / (T)24 * ((T)1 - b2 / (T)30 * ((T)1 - b2 / (T)56));
        } else {
            const T b = FSQRT(b2);
            const T h = FSIN(b * (T)0.5);
            s = FSIN(b) / b;
            q = (T)2 * h * h / b2;
        }
    }
    for (int k = 0; k < 9; k++) {
        p[k] = s * w[k] + q * w2[k];
    }
}

static void FN(init)(hc_att_t *a, const double mat_nb[9])
{
    memset(&a->ST, 0, sizeof a->ST);
    for (int k = 0; k < 9; k++) {
        a->ST.c[k] = (T)mat_nb[k];
    }
    for (int i = 0; i < 3; i++) {
        a->ST.e[i] = (T)(a->earth_rate_n_rad_s[i] * a->period_s);
    }
}

static void FN(step)(hc_att_t *a, const double dtheta_rad[3], uint32_t gap)
{
    const uint8_t alg = a->cfg.algorithm;
    const bool coning = alg == HC_ALG_CONING_1_12 || alg == HC_ALG_CONING_TWO_PREVIOUS;
    T *c = a->ST.c;
    const T d[3] = {(T)dtheta_rad[0], (T)dtheta_rad[1], (T)dtheta_rad[2]};
    if (coning) {
        T cone[3] = {(T)0, (T)0, (T)0}, t[3];
        if (a->have_prev >= 1u) {
            const T k1 = (alg == HC_ALG_CONING_1_12) ? (T)1 / (T)12 : (T)7 / (T)60;
            FN(cross)(t, a->ST.p1, d);
            for (int i = 0; i < 3; i++) {
                cone[i] += k1 * t[i];
            }
        }
        if (alg == HC_ALG_CONING_TWO_PREVIOUS && a->have_prev >= 2u) {
            FN(cross)(t, a->ST.p2, d);
            for (int i = 0; i < 3; i++) {
                cone[i] -= t[i] / (T)60;
            }
        }
        FN(cross)(t, a->ST.alpha, d);
        for (int i = 0; i < 3; i++) {
            a->ST.beta[i] += (T)0.5 * t[i] + cone[i];
            a->ST.p2[i] = a->ST.p1[i];
            a->ST.p1[i] = d[i];
        }
        a->have_prev = (uint8_t)((a->have_prev < 2u) ? a->have_prev + 1u : 2u);
    }
    for (int i = 0; i < 3; i++) {
        a->ST.alpha[i] += d[i];
    }
    a->minor_gaps += gap;
    a->minor_count++;
    if (a->minor_count < a->cfg.update_divider) {
        return;
    }

    const T g = (T)a->minor_gaps;
    T phi[3];
    for (int i = 0; i < 3; i++) {
        phi[i] = a->ST.alpha[i] + (coning ? a->ST.beta[i] : (T)0);
    }
    if (!coning && alg != HC_ALG_INERTIAL_APPENDIX_B) { /* the report: subtract C^T Omega T from the increment */
        for (int i = 0; i < 3; i++) {
            phi[i] -= (c[i] * a->ST.e[0] + c[3 + i] * a->ST.e[1] + c[6 + i] * a->ST.e[2]) * g;
        }
    }
    T p[9];
    FN(phi_minus_i)(p, phi, alg);
    FN(mul_add)(c, p);
    if (coning) { /* NAV turns by eps = Omega_n T g: C <- (I - [eps x] + [eps x]^2 / 2) C */
        const T ex = a->ST.e[0] * g, ey = a->ST.e[1] * g, ez = a->ST.e[2] * g;
        const T xx = ex * ex, yy = ey * ey, zz = ez * ez;
        const T m[9] = {-(T)0.5 * (yy + zz),       ez + (T)0.5 * ex * ey,     -ey + (T)0.5 * ex * ez,
                        -ez + (T)0.5 * ex * ey,     -(T)0.5 * (xx + zz),       ex + (T)0.5 * ey * ez,
                        ey + (T)0.5 * ex * ez,      -ex + (T)0.5 * ey * ez,    -(T)0.5 * (xx + yy)};
        T t[9];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                t[3 * i + j] = m[3 * i] * c[j] + m[3 * i + 1] * c[3 + j] + m[3 * i + 2] * c[6 + j];
            }
        }
        for (int k = 0; k < 9; k++) {
            c[k] += t[k];
        }
    }
    if (a->cfg.orthonormalize) { /* C <- C - (C C^T - I) C / 2 */
        T e[9], t[9];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                e[3 * i + j] = c[3 * i] * c[3 * j] + c[3 * i + 1] * c[3 * j + 1] + c[3 * i + 2] * c[3 * j + 2] -
                               ((i == j) ? (T)1 : (T)0);
            }
        }
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                t[3 * i + j] = e[3 * i] * c[j] + e[3 * i + 1] * c[3 + j] + e[3 * i + 2] * c[6 + j];
            }
        }
        for (int k = 0; k < 9; k++) {
            c[k] -= (T)0.5 * t[k];
        }
    }
    memset(a->ST.alpha, 0, sizeof a->ST.alpha);
    memset(a->ST.beta, 0, sizeof a->ST.beta);
    a->minor_gaps = 0u;
    a->minor_count = 0u;
}

static void FN(matrix)(const hc_att_t *a, double mat_nb[9])
{
    for (int k = 0; k < 9; k++) {
        mat_nb[k] = (double)a->ST.c[k];
    }
}

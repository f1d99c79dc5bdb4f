/* The Gauss–Newton QP of a multiple-shooting OCP in HPIPM, from Python (hypermpc.mpc._hpipm).
 *
 * HPIPM's setters and getters take one stage each: from Python that would be thousands of
 * foreign calls per QP at N = 350. Here one call sets the whole QP from the linearisation's
 * stage blocks and one solves it and writes the step of the decision vector. The HPIPM
 * functions used are declared here (the library ships in CasADi's wheel, its headers do
 * not); each has kept its signature across HPIPM's releases since 0.1.
 *
 * The OCP: w = [x_0, v_0, x_1, v_1, …, x_N], v_k = [u_k, s_k] (s_k: slacks of the soft
 * states, nv = nu + ns). HPIPM's QP in the step: stage 0 has no state (x_0 is the
 * measurement, its step known and eliminated), stages 1 … N-1 states and controls, stage N
 * the state; boxes on the finite bounds; the soft states' boxes soft from node soft_from
 * to N-1 (HPIPM's slacks, Z = 2·soft_l2 and z = soft_l1 on either side).
 *
 * Linearisation blocks (dense, column-major), m = nx + nv:
 *   gaps nx × N, jac nx × N·m (stage k's columns k·m …), grad m × N, hess m × N·m,
 *   grad_n nx, hess_n nx × nx.
 */
#include <stdlib.h>
#include <stddef.h>

typedef size_t hsize;
struct d_ocp_qp_dim;
struct d_ocp_qp;
struct d_ocp_qp_sol;
struct d_ocp_qp_ipm_arg;
struct d_ocp_qp_ipm_ws;

hsize d_ocp_qp_dim_strsize(void);
hsize d_ocp_qp_dim_memsize(int N);
void d_ocp_qp_dim_create(int N, struct d_ocp_qp_dim *dim, void *mem);
void d_ocp_qp_dim_set_nx(int stage, int value, struct d_ocp_qp_dim *dim);
void d_ocp_qp_dim_set_nu(int stage, int value, struct d_ocp_qp_dim *dim);
void d_ocp_qp_dim_set_nbx(int stage, int value, struct d_ocp_qp_dim *dim);
void d_ocp_qp_dim_set_nbu(int stage, int value, struct d_ocp_qp_dim *dim);
void d_ocp_qp_dim_set_ng(int stage, int value, struct d_ocp_qp_dim *dim);
void d_ocp_qp_dim_set_ns(int stage, int value, struct d_ocp_qp_dim *dim);
hsize d_ocp_qp_strsize(void);
hsize d_ocp_qp_memsize(struct d_ocp_qp_dim *dim);
void d_ocp_qp_create(struct d_ocp_qp_dim *dim, struct d_ocp_qp *qp, void *mem);
void d_ocp_qp_set_A(int stage, double *mat, struct d_ocp_qp *qp);
void d_ocp_qp_set_B(int stage, double *mat, struct d_ocp_qp *qp);
void d_ocp_qp_set_b(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_Q(int stage, double *mat, struct d_ocp_qp *qp);
void d_ocp_qp_set_S(int stage, double *mat, struct d_ocp_qp *qp);
void d_ocp_qp_set_R(int stage, double *mat, struct d_ocp_qp *qp);
void d_ocp_qp_set_q(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_r(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_lbx(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_ubx(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_lbu(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_ubu(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_idxbx(int stage, int *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_idxbu(int stage, int *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_idxs_rev(int stage, int *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_Zl(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_Zu(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_zl(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_zu(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_lls(int stage, double *vec, struct d_ocp_qp *qp);
void d_ocp_qp_set_lus(int stage, double *vec, struct d_ocp_qp *qp);
hsize d_ocp_qp_sol_strsize(void);
hsize d_ocp_qp_sol_memsize(struct d_ocp_qp_dim *dim);
void d_ocp_qp_sol_create(struct d_ocp_qp_dim *dim, struct d_ocp_qp_sol *sol, void *mem);
void d_ocp_qp_sol_get_u(int stage, struct d_ocp_qp_sol *sol, double *vec);
void d_ocp_qp_sol_get_x(int stage, struct d_ocp_qp_sol *sol, double *vec);
hsize d_ocp_qp_ipm_arg_strsize(void);
hsize d_ocp_qp_ipm_arg_memsize(struct d_ocp_qp_dim *dim);
void d_ocp_qp_ipm_arg_create(struct d_ocp_qp_dim *dim, struct d_ocp_qp_ipm_arg *arg, void *mem);
void d_ocp_qp_ipm_arg_set_default(int mode, struct d_ocp_qp_ipm_arg *arg);
void d_ocp_qp_ipm_arg_set_iter_max(int *value, struct d_ocp_qp_ipm_arg *arg);
hsize d_ocp_qp_ipm_ws_strsize(void);
hsize d_ocp_qp_ipm_ws_memsize(struct d_ocp_qp_dim *dim, struct d_ocp_qp_ipm_arg *arg);
void d_ocp_qp_ipm_ws_create(struct d_ocp_qp_dim *dim, struct d_ocp_qp_ipm_arg *arg,
                            struct d_ocp_qp_ipm_ws *ws, void *mem);
void d_ocp_qp_ipm_solve(struct d_ocp_qp *qp, struct d_ocp_qp_sol *sol,
                        struct d_ocp_qp_ipm_arg *arg, struct d_ocp_qp_ipm_ws *ws);
void d_ocp_qp_ipm_get_status(struct d_ocp_qp_ipm_ws *ws, int *value);
void d_ocp_qp_ipm_get_iter(struct d_ocp_qp_ipm_ws *ws, int *value);
void d_ocp_qp_ipm_get_max_res_stat(struct d_ocp_qp_ipm_ws *ws, double *value);
void d_ocp_qp_ipm_get_max_res_eq(struct d_ocp_qp_ipm_ws *ws, double *value);
void d_ocp_qp_ipm_get_max_res_ineq(struct d_ocp_qp_ipm_ws *ws, double *value);
void d_ocp_qp_ipm_get_max_res_comp(struct d_ocp_qp_ipm_ws *ws, double *value);

hsize d_part_cond_qp_arg_memsize(int N2);
void d_part_cond_qp_arg_create(int N2, void *arg, void *mem);
void d_part_cond_qp_arg_set_default(void *arg);
void d_part_cond_qp_arg_set_comp_dual_sol_eq(int value, void *arg);
void d_part_cond_qp_arg_set_comp_dual_sol_ineq(int value, void *arg);
void d_part_cond_qp_compute_block_size(int N, int N2, int *block_size);
void d_part_cond_qp_compute_dim(struct d_ocp_qp_dim *dim, int *block_size,
                                struct d_ocp_qp_dim *dim2);
hsize d_part_cond_qp_ws_memsize(struct d_ocp_qp_dim *dim, int *block_size,
                                struct d_ocp_qp_dim *dim2, void *arg);
void d_part_cond_qp_ws_create(struct d_ocp_qp_dim *dim, int *block_size,
                              struct d_ocp_qp_dim *dim2, void *arg, void *ws, void *mem);
void d_part_cond_qp_cond(struct d_ocp_qp *qp, struct d_ocp_qp *qp2, void *arg, void *ws);

/* HPIPM exports no strsize for the partial-condensing structs (a pointer and a size, or a
 * pointer, an int and a size): this is ample room for either. */
#define PART_COND_STRUCT 256
#define N_SETTINGS 2 /* the first attempt's IPM settings and the retry's */

#define HM_ABI 2

/* What hm_create needs, by name (idx_*, *_lo, *_up: the boxed states and controls and
 * their bounds, finite or clipped; soft_x: the soft states, each among idx_x, soft from
 * node soft_from >= 1 with the penalties soft_l1, soft_l2; mode, iter_max: the first
 * attempt's and the retry's IPM settings, mode 0 speed_abs, 1 speed, 2 balance, 3 robust;
 * N2: the partial-condensing horizon, 0 none). */
typedef struct {
    int N, nx, nu, nv;
    int nbx;
    const int *idx_x;
    const double *x_lo, *x_up;
    int nbu;
    const int *idx_u;
    const double *u_lo, *u_up;
    int ns;
    const int *soft_x;
    int soft_from;
    double soft_l1, soft_l2;
    int mode[N_SETTINGS], iter_max[N_SETTINGS];
    int N2;
} hm_problem;

/* What hm_solve reports besides the status: HPIPM's iterations and its largest residuals. */
typedef struct {
    int status, iterations;
    double res_stat, res_eq, res_ineq, res_comp;
} hm_info;

typedef struct {
    int N, nx, nu, nv, nbx, nbu, ns, soft_from;
    int *dims; /* nx, nu, nbx, nbu, ns per stage: 5 (N + 1) */
    int *idx_x, *idx_u, *soft_x; /* boxed states and controls; the soft states */
    double *x_lo, *x_up, *u_lo, *u_up, *s_lo, *s_up;
    double *tmp; /* per-stage Q, S, R, r, bounds, b_0 */
    struct d_ocp_qp_dim *dim;
    struct d_ocp_qp *qp;
    struct d_ocp_qp_sol *sol;
    struct d_ocp_qp_ipm_arg *arg[N_SETTINGS];
    struct d_ocp_qp_ipm_ws *ws[N_SETTINGS];
    /* partial condensing (N2 > 0): the IPM solves the condensed QP, expanded back here */
    int N2;
    int *block_size;
    struct d_ocp_qp_dim *dim2;
    struct d_ocp_qp *qp2;
    struct d_ocp_qp_sol *sol2;
    void *cond_arg, *cond_ws;
    /* the last hm_set's data, for the expansion and the step */
    const double *jac, *gaps, *w;
    double *dx0, *b0;
    double *u2, *x2; /* a condensed stage's controls; a state and the next */
    void *blocks[48]; /* every allocation, freed by hm_free */
    int n_blocks;
} hm_qp;

static void *hm_alloc(hm_qp *h, hsize size) {
    if (h->n_blocks >= 48) return NULL;
    void *p = calloc(1, size ? size : 1);
    if (p) h->blocks[h->n_blocks++] = p;
    return p;
}

void hm_free(hm_qp *h) {
    if (!h) return;
    for (int i = 0; i < h->n_blocks; i++) free(h->blocks[i]);
    free(h);
}

/* Build the QP once (the fields of hm_problem, above). Returns NULL when memory runs out. */
static hm_qp *hm_build(int N, int nx, int nu, int nv, int nbx, const int *idx_x,
                       const double *x_lo, const double *x_up, int nbu, const int *idx_u,
                       const double *u_lo, const double *u_up, int ns, const int *soft_x,
                       int soft_from, double soft_l1, double soft_l2, const int *mode,
                       const int *iter_max, int N2) {
    hm_qp *h = calloc(1, sizeof(hm_qp));
    if (!h) return NULL;
    h->N = N; h->nx = nx; h->nu = nu; h->nv = nv; h->nbx = nbx; h->nbu = nbu; h->ns = ns;
    h->soft_from = soft_from;
    h->dims = hm_alloc(h, 5 * (N + 1) * sizeof(int));
    h->idx_x = hm_alloc(h, (nbx + nbu + ns + 1) * sizeof(int));
    h->x_lo = hm_alloc(h, (2 * nbx + 2 * nbu + 2 * ns + 1) * sizeof(double));
    int m = nx + nv;
    h->tmp = hm_alloc(h, (m * m + 2 * (nbx + nbu) + 2 * nx + 4 * ns + 8) * sizeof(double));
    h->u2 = hm_alloc(h, ((hsize) nu * (N + 1) + 2 * nx + 2) * sizeof(double));
    if (!h->dims || !h->idx_x || !h->x_lo || !h->tmp || !h->u2) { hm_free(h); return NULL; }
    h->x2 = h->u2 + (hsize) nu * (N + 1);
    h->idx_u = h->idx_x + nbx; h->soft_x = h->idx_u + nbu;
    h->x_up = h->x_lo + nbx; h->u_lo = h->x_up + nbx; h->u_up = h->u_lo + nbu;
    h->s_lo = h->u_up + nbu; h->s_up = h->s_lo + ns;
    h->dx0 = h->tmp + m * m + 2 * (nbx + nbu); h->b0 = h->dx0 + nx;
    for (int j = 0; j < nbx; j++) { h->idx_x[j] = idx_x[j]; h->x_lo[j] = x_lo[j]; h->x_up[j] = x_up[j]; }
    for (int j = 0; j < nbu; j++) { h->idx_u[j] = idx_u[j]; h->u_lo[j] = u_lo[j]; h->u_up[j] = u_up[j]; }
    int *d_nx = h->dims, *d_nu = d_nx + N + 1, *d_nbx = d_nu + N + 1, *d_nbu = d_nbx + N + 1,
        *d_ns = d_nbu + N + 1;
    for (int k = 0; k <= N; k++) {
        d_nx[k] = k ? nx : 0;
        d_nu[k] = k < N ? nu : 0;
        d_nbx[k] = k ? nbx : 0;
        d_nbu[k] = k < N ? nbu : 0;
        d_ns[k] = (k >= soft_from && k < N) ? ns : 0;
    }
    int *soft_pos = hm_alloc(h, (ns + 1) * sizeof(int)); /* position among the stage's [bu, bx] */
    if (!soft_pos) { hm_free(h); return NULL; }
    for (int j = 0; j < ns; j++) {
        h->soft_x[j] = soft_x[j];
        soft_pos[j] = -1;
        for (int i = 0; i < nbx; i++)
            if (idx_x[i] == soft_x[j]) { soft_pos[j] = nbu + i; h->s_lo[j] = x_lo[i]; h->s_up[j] = x_up[i]; }
        if (soft_pos[j] < 0) { hm_free(h); return NULL; }
    }
    h->dim = hm_alloc(h, d_ocp_qp_dim_strsize());
    void *dim_mem = hm_alloc(h, d_ocp_qp_dim_memsize(N));
    if (!h->dim || !dim_mem) { hm_free(h); return NULL; }
    d_ocp_qp_dim_create(N, h->dim, dim_mem);
    for (int k = 0; k <= N; k++) {
        d_ocp_qp_dim_set_nx(k, d_nx[k], h->dim);
        d_ocp_qp_dim_set_nu(k, d_nu[k], h->dim);
        d_ocp_qp_dim_set_nbx(k, d_nbx[k], h->dim);
        d_ocp_qp_dim_set_nbu(k, d_nbu[k], h->dim);
        d_ocp_qp_dim_set_ng(k, 0, h->dim);
        d_ocp_qp_dim_set_ns(k, d_ns[k], h->dim);
    }
    h->qp = hm_alloc(h, d_ocp_qp_strsize());
    void *qp_mem = hm_alloc(h, d_ocp_qp_memsize(h->dim));
    h->sol = hm_alloc(h, d_ocp_qp_sol_strsize());
    void *sol_mem = hm_alloc(h, d_ocp_qp_sol_memsize(h->dim));
    int *rev = hm_alloc(h, (nbx + nbu + 1) * sizeof(int));
    double *weights = hm_alloc(h, (4 * ns + 1) * sizeof(double));
    if (!h->qp || !qp_mem || !h->sol || !sol_mem || !rev || !weights) { hm_free(h); return NULL; }
    d_ocp_qp_create(h->dim, h->qp, qp_mem);
    d_ocp_qp_sol_create(h->dim, h->sol, sol_mem);
    for (int j = 0; j < nbx + nbu; j++) rev[j] = -1;
    for (int j = 0; j < ns; j++) {
        rev[soft_pos[j]] = j;
        weights[j] = 2.0 * soft_l2; weights[ns + j] = soft_l1; /* Z and z */
        weights[2 * ns + j] = 0.0; /* slacks >= 0 */
    }
    for (int k = 0; k <= N; k++) {
        if (d_nbx[k]) d_ocp_qp_set_idxbx(k, h->idx_x, h->qp);
        if (d_nbu[k]) d_ocp_qp_set_idxbu(k, h->idx_u, h->qp);
        if (d_ns[k]) {
            d_ocp_qp_set_idxs_rev(k, rev, h->qp);
            d_ocp_qp_set_Zl(k, weights, h->qp);
            d_ocp_qp_set_Zu(k, weights, h->qp);
            d_ocp_qp_set_zl(k, weights + ns, h->qp);
            d_ocp_qp_set_zu(k, weights + ns, h->qp);
            d_ocp_qp_set_lls(k, weights + 2 * ns, h->qp);
            d_ocp_qp_set_lus(k, weights + 2 * ns, h->qp);
        }
    }
    struct d_ocp_qp_dim *ipm_dim = h->dim;
    h->N2 = (N2 > 0 && N2 < N) ? N2 : 0;
    if (h->N2) {
        h->block_size = hm_alloc(h, (h->N2 + 1) * sizeof(int));
        h->dim2 = hm_alloc(h, d_ocp_qp_dim_strsize());
        void *dim2_mem = hm_alloc(h, d_ocp_qp_dim_memsize(h->N2));
        if (!h->block_size || !h->dim2 || !dim2_mem) { hm_free(h); return NULL; }
        d_ocp_qp_dim_create(h->N2, h->dim2, dim2_mem);
        d_part_cond_qp_compute_block_size(N, h->N2, h->block_size);
        d_part_cond_qp_compute_dim(h->dim, h->block_size, h->dim2);
        h->cond_arg = hm_alloc(h, PART_COND_STRUCT);
        void *cond_arg_mem = hm_alloc(h, d_part_cond_qp_arg_memsize(h->N2));
        if (!h->cond_arg || !cond_arg_mem) { hm_free(h); return NULL; }
        d_part_cond_qp_arg_create(h->N2, h->cond_arg, cond_arg_mem);
        d_part_cond_qp_arg_set_default(h->cond_arg);
        h->cond_ws = hm_alloc(h, PART_COND_STRUCT);
        void *cond_ws_mem = hm_alloc(h, d_part_cond_qp_ws_memsize(h->dim, h->block_size,
                                                                   h->dim2, h->cond_arg));
        if (!h->cond_ws || !cond_ws_mem) { hm_free(h); return NULL; }
        d_part_cond_qp_ws_create(h->dim, h->block_size, h->dim2, h->cond_arg, h->cond_ws,
                                 cond_ws_mem);
        h->qp2 = hm_alloc(h, d_ocp_qp_strsize());
        void *qp2_mem = hm_alloc(h, d_ocp_qp_memsize(h->dim2));
        h->sol2 = hm_alloc(h, d_ocp_qp_sol_strsize());
        void *sol2_mem = hm_alloc(h, d_ocp_qp_sol_memsize(h->dim2));
        if (!h->qp2 || !qp2_mem || !h->sol2 || !sol2_mem) { hm_free(h); return NULL; }
        d_ocp_qp_create(h->dim2, h->qp2, qp2_mem);
        d_ocp_qp_sol_create(h->dim2, h->sol2, sol2_mem);
        ipm_dim = h->dim2;
    }
    for (int i = 0; i < N_SETTINGS; i++) {
        h->arg[i] = hm_alloc(h, d_ocp_qp_ipm_arg_strsize());
        void *arg_mem = hm_alloc(h, d_ocp_qp_ipm_arg_memsize(ipm_dim));
        if (!h->arg[i] || !arg_mem) { hm_free(h); return NULL; }
        d_ocp_qp_ipm_arg_create(ipm_dim, h->arg[i], arg_mem);
        d_ocp_qp_ipm_arg_set_default(mode[i], h->arg[i]);
        int it = iter_max[i];
        d_ocp_qp_ipm_arg_set_iter_max(&it, h->arg[i]);
        h->ws[i] = hm_alloc(h, d_ocp_qp_ipm_ws_strsize());
        void *ws_mem = hm_alloc(h, d_ocp_qp_ipm_ws_memsize(ipm_dim, h->arg[i]));
        if (!h->ws[i] || !ws_mem) { hm_free(h); return NULL; }
        d_ocp_qp_ipm_ws_create(ipm_dim, h->arg[i], h->ws[i], ws_mem);
    }
    return h;
}

/* The interface's layout version: the Python side (hypermpc.mpc._hpipm) declares the same
 * structs and checks this, and both sizes, when it loads the library. */
int hm_abi(void) { return HM_ABI; }
hsize hm_problem_size(void) { return sizeof(hm_problem); }
hsize hm_info_size(void) { return sizeof(hm_info); }

hm_qp *hm_create(const hm_problem *p) {
    if (!p) return NULL;
    return hm_build(p->N, p->nx, p->nu, p->nv, p->nbx, p->idx_x, p->x_lo, p->x_up, p->nbu,
                    p->idx_u, p->u_lo, p->u_up, p->ns, p->soft_x, p->soft_from, p->soft_l1,
                    p->soft_l2, p->mode, p->iter_max, p->N2);
}

/* Set the QP at the iterate w with the measured state x0 from the linearisation's blocks
 * (layout above). The blocks and w must stay alive until hm_solve has returned. */
void hm_set(hm_qp *h, const double *gaps, const double *jac, const double *grad,
            const double *hess, const double *grad_n, const double *hess_n, const double *w,
            const double *x0) {
    const int N = h->N, nx = h->nx, nu = h->nu, m = nx + h->nv;
    double *Q = h->tmp, *S = Q + nx * nx, *R = S + nu * nx, *r = R + nu * nu;
    double *lb = h->tmp + m * m, *ub = lb + h->nbx + h->nbu;
    h->jac = jac; h->gaps = gaps; h->w = w;
    for (int i = 0; i < nx; i++) h->dx0[i] = x0[i] - w[i];
    for (int k = 0; k <= N; k++) {
        const double *H = hess + (hsize) k * m * m, *g = grad + (hsize) k * m;
        const double *xk = w + (hsize) k * m;
        if (k < N) {
            const double *J = jac + (hsize) k * m * nx;
            if (k == 0) { /* b_0 = gap_0 + A_0 Δx_0, r_0 = r + S_0 Δx_0 */
                for (int i = 0; i < nx; i++) {
                    double v = gaps[i];
                    for (int c = 0; c < nx; c++) v += J[i + c * nx] * h->dx0[c];
                    h->b0[i] = v;
                }
                d_ocp_qp_set_b(0, h->b0, h->qp);
            } else {
                d_ocp_qp_set_A(k, (double *) J, h->qp);
                d_ocp_qp_set_b(k, (double *) (gaps + (hsize) k * nx), h->qp);
            }
            d_ocp_qp_set_B(k, (double *) (J + nx * nx), h->qp);
            for (int c = 0; c < nu; c++) {
                for (int i = 0; i < nu; i++) R[i + c * nu] = H[(nx + i) + (nx + c) * m];
            }
            for (int c = 0; c < nx; c++) {
                for (int i = 0; i < nu; i++) S[i + c * nu] = H[(nx + i) + c * m];
            }
            for (int i = 0; i < nu; i++) r[i] = g[nx + i];
            if (k == 0) {
                for (int i = 0; i < nu; i++)
                    for (int c = 0; c < nx; c++) r[i] += S[i + c * nu] * h->dx0[c];
            }
            d_ocp_qp_set_R(k, R, h->qp);
            d_ocp_qp_set_r(k, r, h->qp);
            if (h->nbu) {
                for (int j = 0; j < h->nbu; j++) {
                    double u = xk[nx + h->idx_u[j]];
                    lb[j] = h->u_lo[j] - u; ub[j] = h->u_up[j] - u;
                }
                d_ocp_qp_set_lbu(k, lb, h->qp);
                d_ocp_qp_set_ubu(k, ub, h->qp);
            }
        }
        if (k > 0) {
            const double *Hx = k < N ? H : hess_n;
            const int ld = k < N ? m : nx;
            for (int c = 0; c < nx; c++)
                for (int i = 0; i < nx; i++) Q[i + c * nx] = Hx[i + c * ld];
            d_ocp_qp_set_Q(k, Q, h->qp);
            d_ocp_qp_set_q(k, (double *) (k < N ? g : grad_n), h->qp);
            if (k < N) d_ocp_qp_set_S(k, S, h->qp);
            if (h->nbx) {
                for (int j = 0; j < h->nbx; j++) {
                    double x = xk[h->idx_x[j]];
                    lb[j] = h->x_lo[j] - x; ub[j] = h->x_up[j] - x;
                }
                d_ocp_qp_set_lbx(k, lb, h->qp);
                d_ocp_qp_set_ubx(k, ub, h->qp);
            }
        }
    }
}

/* The step of stage k from [u_k, x_k]: write Δu_k, Δx_k and the slack steps. */
static void hm_put(hm_qp *h, int k, const double *u, const double *x, double *step) {
    const int nx = h->nx, nu = h->nu, m = nx + h->nv;
    double *sk = step + (hsize) k * m;
    if (k > 0) for (int i = 0; i < nx; i++) sk[i] = x[i];
    if (k < h->N) {
        for (int i = 0; i < nu; i++) sk[nx + i] = u[i];
        /* HPIPM's slacks at the solution are the soft states' violations of their box;
         * w holds them absolute: 0 at the nodes with a hard box */
        const double *wk = h->w + (hsize) k * m;
        for (int j = 0; j < h->ns; j++) {
            double s = 0.0;
            if (k >= h->soft_from) {
                double xs = wk[h->soft_x[j]] + sk[h->soft_x[j]];
                double lo = h->s_lo[j] - xs, up = xs - h->s_up[j];
                s = lo > up ? lo : up;
                if (s < 0.0) s = 0.0;
            }
            sk[nx + nu + j] = s - wk[nx + nu + j];
        }
    }
}

/* Expand the condensed solution: each condensed stage holds its block's first state and
 * its inputs in reverse order [u_{k+bs-1}, …, u_k]; the states inside a block follow from
 * the dynamics. (HPIPM's part_cond_qp_expand_sol crashes in the build in CasADi's wheel.) */
static void hm_expand(hm_qp *h, double *step, double *u2, double *x, double *next) {
    const int nx = h->nx, nu = h->nu;
    int k = 0;
    for (int ii = 0; ii <= h->N2; ii++) {
        int bs = h->block_size[ii];
        if (k > 0) d_ocp_qp_sol_get_x(ii, h->sol2, x);
        if (ii < h->N2) d_ocp_qp_sol_get_u(ii, h->sol2, u2);
        for (int j = 0; j < bs; j++, k++) {
            const double *u = u2 + (hsize) (bs - 1 - j) * nu;
            hm_put(h, k, u, x, step);
            if (j + 1 < bs) {
                const double *J = h->jac + (hsize) k * (nx + h->nv) * nx, *B = J + nx * nx;
                const double *b = k ? h->gaps + (hsize) k * nx : h->b0;
                for (int i = 0; i < nx; i++) {
                    double v = b[i];
                    if (k > 0) for (int c = 0; c < nx; c++) v += J[i + c * nx] * x[c];
                    for (int c = 0; c < nu; c++) v += B[i + c * nx] * u[c];
                    next[i] = v;
                }
                for (int i = 0; i < nx; i++) x[i] = next[i];
            }
        }
        if (ii == h->N2) hm_put(h, k, NULL, x, step); /* stage N alone */
    }
}

/* Solve with settings `which` (0 first attempt, 1 retry), write the step Δw (the layout of
 * w) and fill info. Returns HPIPM's status (0 solved, 1 iteration limit, 2 minimum step,
 * 3 NaN, 4 inconsistent equalities). */
int hm_solve(hm_qp *h, int which, double *step, hm_info *info) {
    const int nx = h->nx;
    struct d_ocp_qp_ipm_ws *ws = h->ws[which];
    if (h->N2) {
        d_part_cond_qp_cond(h->qp, h->qp2, h->cond_arg, h->cond_ws);
        d_ocp_qp_ipm_solve(h->qp2, h->sol2, h->arg[which], ws);
    } else {
        d_ocp_qp_ipm_solve(h->qp, h->sol, h->arg[which], ws);
    }
    int status = 0, iter = 0;
    d_ocp_qp_ipm_get_status(ws, &status);
    d_ocp_qp_ipm_get_iter(ws, &iter);
    info->status = status;
    info->iterations = iter;
    d_ocp_qp_ipm_get_max_res_stat(ws, &info->res_stat);
    d_ocp_qp_ipm_get_max_res_eq(ws, &info->res_eq);
    d_ocp_qp_ipm_get_max_res_ineq(ws, &info->res_ineq);
    d_ocp_qp_ipm_get_max_res_comp(ws, &info->res_comp);
    for (int i = 0; i < nx; i++) step[i] = h->dx0[i];
    if (h->N2) {
        hm_expand(h, step, h->u2, h->x2, h->x2 + nx);
        return status;
    }
    for (int k = 0; k <= h->N; k++) {
        if (k < h->N) d_ocp_qp_sol_get_u(k, h->sol, h->u2);
        if (k > 0) d_ocp_qp_sol_get_x(k, h->sol, h->x2);
        hm_put(h, k, h->u2, h->x2, step);
    }
    return status;
}

/* The MPC's QP handed to HPIPM directly, with HPIPM's structures built once and reused.
 *
 * CasADi's `conic` interface to HPIPM allocates and creates every HPIPM structure on each call and reaches it
 * through CasADi's call machinery. This file takes the very same inputs (the sparse QP that `qp_data` writes:
 * H's and A's nonzeros, g, the bounds, the primal warm start) and gives HPIPM the very same numbers CasADi's
 * interface gives it: Q, R = H / 2, q, r = g / 2, A and B of each gap row block with its sign turned (their
 * x_{k+1} coefficient is 1, which Python checks), b = the gap rows' bound, C and D of the path rows, lower
 * bounds raised to -inf and upper bounds lowered to +inf, the primal warm start. The solution and workspace
 * are created once and reused: with warm_start 1 HPIPM sets every multiplier and slack afresh on each solve. The index maps come from Python
 * (robotxr1_cli/env/qp_direct.py), which checks the layout before it builds them.
 *
 * Built by robotxr1_cli/env/codegen.py against the HPIPM and BLASFEO that ship inside CasADi's wheel.
 */
#include <stdlib.h>
#include <string.h>

#include "hpipm_d_ocp_qp_dim.h"
#include "hpipm_d_ocp_qp.h"
#include "hpipm_d_ocp_qp_sol.h"
#include "hpipm_d_ocp_qp_ipm.h"

typedef struct {
    int N, nx, nu, ng, nw, na, nnz_h, nnz_a;
    double inf;
    struct d_ocp_qp_dim dim;
    struct d_ocp_qp qp;
    struct d_ocp_qp_sol sol;
    struct d_ocp_qp_ipm_arg arg;
    struct d_ocp_qp_ipm_ws ws;
    void *dim_mem, *qp_mem, *sol_mem, *arg_mem, *ws_mem;
    hpipm_size_t sol_size, ws_size;
    /* index maps, copied in at creation */
    int *a_dst;     /* for each nonzero of A: its place in blocks, or -1 (the gap rows' identity) */
    double *a_sgn;  /* its factor (-1 for the gap rows, 1 for the path rows) */
    int *h_dst;     /* for each nonzero of H (diagonal): its place in blocks */
    int *w_dst;     /* for each variable: its place in the x/u blocks (for g, bounds and the warm start) */
    int *w_isx;     /* 1 where the variable is a state */
    int *ba_dst;    /* for each row of A: its place in b (gap rows) or lg/ug (path rows) */
    int *ba_gap;    /* 1 for a gap row */
    double *blocks; /* every stage's matrices and vectors, one allocation */
    /* HPIPM's pointer arrays, one entry per stage */
    double **A, **B, **b, **Q, **S, **R, **q, **r, **lbx, **ubx, **lbu, **ubu, **C, **D, **lg, **ug, **x, **u;
    double **Zl, **Zu, **zl, **zu, **ls, **us;
    int **idxbx, **idxbu, **idxs;
    int *ix;        /* 0..max(nx, nu)-1, every stage's box index list */
    int *nxs, *nus, *nbxs, *nbus, *ngs, *nss;
    int off[19];    /* one stage's block offsets (O_END + 1 entries, the last its size), made once */
} rxr_hpipm;

/* Offsets of one stage's blocks inside `blocks`; the same for every stage (stage N leaves its u parts unused). */
enum { O_A, O_B, O_b, O_Q, O_S, O_R, O_q, O_r, O_lbx, O_ubx, O_lbu, O_ubu, O_C, O_D, O_lg, O_ug, O_x, O_u, O_END };

static void stage_offsets(int nx, int nu, int ng, int *off) {
    int size[O_END] = {nx * nx, nx * nu, nx, nx * nx, nu * nx, nu * nu, nx, nu, nx, nx, nu, nu, ng * nx, ng * nu,
                       ng, ng, nx, nu};
    int o = 0;
    for (int i = 0; i < O_END; i++) {
        off[i] = o;
        o += size[i];
    }
    off[O_END] = o;  /* one stage's size: off has O_END + 1 entries */
}

/* The offsets (O_END + 1 entries, the last one a stage's size) for Python's index maps. */
int rxr_hpipm_stage_offsets(int nx, int nu, int ng, int *off) {
    stage_offsets(nx, nu, ng, off);
    return off[O_END];
}

void rxr_hpipm_free(rxr_hpipm *h) {
    if (!h) return;
    free(h->dim_mem); free(h->qp_mem); free(h->sol_mem); free(h->arg_mem); free(h->ws_mem);
    free(h->a_dst); free(h->a_sgn); free(h->h_dst); free(h->w_dst); free(h->w_isx); free(h->ba_dst);
    free(h->ba_gap); free(h->blocks); free(h->A); free(h->idxbx); free(h->ix); free(h->nxs);
    free(h);
}

/* mode: 0 speed_abs, 1 speed, 2 balance, 3 robust (HPIPM's enum). */
rxr_hpipm *rxr_hpipm_new(int N, int nx, int nu, int ng, int nnz_h, int nnz_a, const int *h_dst, const int *a_dst,
                         const double *a_sgn, const int *w_dst, const int *w_isx, const int *ba_dst,
                         const int *ba_gap, int mode, int iter_max, int warm_start, double tol, double inf) {
    rxr_hpipm *h = calloc(1, sizeof(rxr_hpipm));
    if (!h) return NULL;
    int *off = h->off;
    stage_offsets(nx, nu, ng, off);
    int per = off[O_END], S1 = N + 1;
    h->N = N; h->nx = nx; h->nu = nu; h->ng = ng; h->inf = inf;
    h->nw = N * (nx + nu) + nx;
    h->na = N * (nx + ng);
    h->nnz_h = nnz_h; h->nnz_a = nnz_a;
    h->a_dst = malloc(sizeof(int) * nnz_a); h->a_sgn = malloc(sizeof(double) * nnz_a);
    h->h_dst = malloc(sizeof(int) * nnz_h);
    h->w_dst = malloc(sizeof(int) * h->nw); h->w_isx = malloc(sizeof(int) * h->nw);
    h->ba_dst = malloc(sizeof(int) * h->na); h->ba_gap = malloc(sizeof(int) * h->na);
    h->blocks = calloc((size_t)per * S1, sizeof(double));
    h->A = calloc((size_t)24 * S1, sizeof(double *));  /* 24 pointer arrays of N+1 */
    h->idxbx = calloc((size_t)3 * S1, sizeof(int *));
    h->ix = malloc(sizeof(int) * (nx > nu ? nx : nu));
    h->nxs = malloc(sizeof(int) * 6 * S1);
    if (!h->a_dst || !h->a_sgn || !h->h_dst || !h->w_dst || !h->w_isx || !h->ba_dst || !h->ba_gap || !h->blocks ||
        !h->A || !h->idxbx || !h->ix || !h->nxs) {
        rxr_hpipm_free(h);
        return NULL;
    }
    memcpy(h->a_dst, a_dst, sizeof(int) * nnz_a); memcpy(h->a_sgn, a_sgn, sizeof(double) * nnz_a);
    memcpy(h->h_dst, h_dst, sizeof(int) * nnz_h);
    memcpy(h->w_dst, w_dst, sizeof(int) * h->nw); memcpy(h->w_isx, w_isx, sizeof(int) * h->nw);
    memcpy(h->ba_dst, ba_dst, sizeof(int) * h->na); memcpy(h->ba_gap, ba_gap, sizeof(int) * h->na);
    double ***p[24] = {&h->A, &h->B, &h->b, &h->Q, &h->S, &h->R, &h->q, &h->r, &h->lbx, &h->ubx, &h->lbu, &h->ubu,
                       &h->C, &h->D, &h->lg, &h->ug, &h->x, &h->u, &h->Zl, &h->Zu, &h->zl, &h->zu, &h->ls, &h->us};
    double **base = h->A;
    for (int i = 0; i < 24; i++) *p[i] = base + (size_t)i * S1;
    h->idxbu = h->idxbx + S1;
    h->idxs = h->idxbx + 2 * S1;
    for (int i = 0; i < (nx > nu ? nx : nu); i++) h->ix[i] = i;
    h->nus = h->nxs + S1; h->nbxs = h->nxs + 2 * S1; h->nbus = h->nxs + 3 * S1; h->ngs = h->nxs + 4 * S1;
    h->nss = h->nxs + 5 * S1;
    for (int k = 0; k < S1; k++) {
        double *st = h->blocks + (size_t)k * per;
        for (int i = 0; i < O_END; i++) (*p[i])[k] = st + off[i];
        h->idxbx[k] = h->ix; h->idxbu[k] = h->ix; h->idxs[k] = NULL;
        h->nxs[k] = nx; h->nus[k] = k < N ? nu : 0; h->nbxs[k] = nx; h->nbus[k] = h->nus[k];
        h->ngs[k] = k < N ? ng : 0; h->nss[k] = 0;
    }
    h->dim_mem = malloc(d_ocp_qp_dim_memsize(N));
    if (!h->dim_mem) { rxr_hpipm_free(h); return NULL; }
    d_ocp_qp_dim_create(N, &h->dim, h->dim_mem);
    d_ocp_qp_dim_set_all(h->nxs, h->nus, h->nbxs, h->nbus, h->ngs, h->nss, &h->dim);
    h->qp_mem = malloc(d_ocp_qp_memsize(&h->dim));
    h->sol_size = d_ocp_qp_sol_memsize(&h->dim);
    h->sol_mem = malloc(h->sol_size);
    h->arg_mem = malloc(d_ocp_qp_ipm_arg_memsize(&h->dim));
    if (!h->qp_mem || !h->sol_mem || !h->arg_mem) { rxr_hpipm_free(h); return NULL; }
    d_ocp_qp_create(&h->dim, &h->qp, h->qp_mem);
    d_ocp_qp_ipm_arg_create(&h->dim, &h->arg, h->arg_mem);
    d_ocp_qp_ipm_arg_set_default((enum hpipm_mode)mode, &h->arg);
    h->arg.iter_max = iter_max;
    h->arg.warm_start = warm_start;
    h->arg.res_g_max = tol; h->arg.res_b_max = tol; h->arg.res_d_max = tol; h->arg.res_m_max = tol;
    h->ws_size = d_ocp_qp_ipm_ws_memsize(&h->dim, &h->arg);
    h->ws_mem = malloc(h->ws_size);
    if (!h->ws_mem) { rxr_hpipm_free(h); return NULL; }
    memset(h->sol_mem, 0, h->sol_size);
    d_ocp_qp_sol_create(&h->dim, &h->sol, h->sol_mem);
    memset(h->ws_mem, 0, h->ws_size);
    d_ocp_qp_ipm_ws_create(&h->dim, &h->arg, &h->ws, h->ws_mem);
    return h;
}

/* As CasADi's interface does: a lower bound is raised to -inf at least, an upper bound lowered to +inf at most. */
static double lower(double v, double inf) { return v < -inf ? -inf : v; }
static double upper(double v, double inf) { return v > inf ? inf : v; }

/* One QP: H's and A's nonzeros (CasADi's column-compressed order), g, lba, uba, lbx, ubx, the primal warm start
 * w0. Writes the solution into w; returns HPIPM's status (0 solved, 1 iteration limit, 2 minimum step, 3 NaN)
 * and its iteration count in *iter. */
int rxr_hpipm_solve(rxr_hpipm *h, const double *H, const double *g, const double *A, const double *lba,
                    const double *uba, const double *lbx, const double *ubx, const double *w0, double *w, int *iter) {
    double *bl = h->blocks;
    for (int i = 0; i < h->nnz_a; i++)
        if (h->a_dst[i] >= 0) bl[h->a_dst[i]] = h->a_sgn[i] * A[i];
    for (int i = 0; i < h->nnz_h; i++) bl[h->h_dst[i]] = 0.5 * H[i];
    for (int i = 0; i < h->na; i++) {
        int d = h->ba_dst[i];
        if (h->ba_gap[i]) {
            bl[d] = lba[i];                     /* b (lba == uba on a gap row) */
        } else {
            bl[d] = lower(lba[i], h->inf);      /* lg; ug sits ng entries later */
            bl[d + h->ng] = upper(uba[i], h->inf);
        }
    }
    const int *off = h->off;
    int per = off[O_END];
    for (int i = 0; i < h->nw; i++) {
        int d = h->w_dst[i], k = d / per, j = d - k * per;
        double *st = bl + (size_t)k * per;
        bl[d] = w0[i];  /* the primal warm start, in the x or u block */
        if (h->w_isx[i]) {
            int e = j - off[O_x];
            st[off[O_q] + e] = 0.5 * g[i];
            st[off[O_lbx] + e] = lower(lbx[i], h->inf);
            st[off[O_ubx] + e] = upper(ubx[i], h->inf);
        } else {
            int e = j - off[O_u];
            st[off[O_r] + e] = 0.5 * g[i];
            st[off[O_lbu] + e] = lower(lbx[i], h->inf);
            st[off[O_ubu] + e] = upper(ubx[i], h->inf);
        }
    }
    d_ocp_qp_set_all(h->A, h->B, h->b, h->Q, h->S, h->R, h->q, h->r, h->idxbx, h->lbx, h->ubx, h->idxbu, h->lbu,
                     h->ubu, h->C, h->D, h->lg, h->ug, h->Zl, h->Zu, h->zl, h->zu, h->idxs, NULL, h->ls, h->us,
                     &h->qp);
    for (int k = 0; k <= h->N; k++) {
        d_ocp_qp_sol_set_u(k, h->u[k], &h->sol);
        d_ocp_qp_sol_set_x(k, h->x[k], &h->sol);
    }
    d_ocp_qp_ipm_solve(&h->qp, &h->sol, &h->arg, &h->ws);
    int status = 0;
    d_ocp_qp_ipm_get_status(&h->ws, &status);
    d_ocp_qp_ipm_get_iter(&h->ws, iter);
    for (int k = 0; k <= h->N; k++) {
        d_ocp_qp_sol_get_u(k, &h->sol, h->u[k]);
        d_ocp_qp_sol_get_x(k, &h->sol, h->x[k]);
    }
    for (int i = 0; i < h->nw; i++) w[i] = bl[h->w_dst[i]];
    return status;
}

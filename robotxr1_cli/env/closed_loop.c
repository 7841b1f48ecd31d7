/* The closed loop in C: the MPC's solve and the simulator's step, one control period after another, with no
 * Python between them.
 *
 * Each piece does what its Python twin does (robotxr1_cli/env/mpc.py: MPC.solve, _shift, _stage_data, _pack,
 * _unpack, command; robotxr1_cli/env/sim/simulator.py: Simulator.frenet_state, step, _step_halting, _collides,
 * _sample), with the same floating-point operations in the same order: numpy's interp, its remainder, its
 * maximum and minimum are written out below as numpy computes them. The generated C of `qp_data` and of the
 * plant is called through the function pointers CasADi's code generation exports, and the QP goes to HPIPM
 * as in hpipm_direct.c. Built without contraction into fused multiply-adds (robotxr1_cli/env/codegen.py).
 *
 * Python (robotxr1_cli/env/closed_loop.py) owns every buffer, fills the context before a drive and reads the
 * state back after it; it checks the context's size against its own mirror of the struct.
 */
#include <math.h>
#include <string.h>
#include <time.h>

#include "hpipm_direct.c"
#include "track_project.c"

typedef int (*casadi_fn)(const double **arg, double **res, long long *iw, double *w, int mem);

enum { NX = 5, NU = 4, NZ = NX + NU, NSTAGE = 6, NF = 16, PX = 7 };  /* sizes; NF: a sample's fields */
enum { MAX_ARGS = 16 };  /* a generated function's argument arrays (Python checks its sizes fit) */
enum { RUN_ALL = 0, RUN_STEP_FALSE = 1, RUN_PRE = 2, RUN_BRAKE = 3, RUN_TIME = 4, RUN_AHEAD = 5, RUN_HI = 6,
       RUN_LO = 7 };

typedef struct {
    /* the track's tables (m + 1 rows) */
    const double *ts, *tx, *ty, *psi, *kappa, *vx, *dl, *dr;
    long m, proj_w;
    double length, speed_scaling;
    /* the MPC */
    long N, iterations, warmup, lookahead;
    double dt, accel_ff, margin, v_max, v_min, a_min, a_max;
    const double *t;             /* N + 1 stage times */
    double *X, *U, *Xw, *Uw;     /* the plan (N+1 x NX, N x NU, row-major) and a working copy */
    long has_plan, shifts, solves, failures, brakes, u_writes;  /* u_writes: times U was written this drive */
    /* qp_data and HPIPM */
    casadi_fn qp_data;
    long long *qp_iw;
    double *qp_w;
    double *w_in, *x0, *stage, *weights, *h, *g, *a, *lba, *uba, *lbx, *ubx, *w_sol;
    long nw, na;
    rxr_hpipm *hp;
    /* the simulator */
    casadi_fn plant;
    long long *pl_iw;
    double *pl_w;
    long chunks, halt, sample_every, steer_d, t_chunks, collided, touching, contacts;
    double chunk_s, s, n, progress, contact_s;
    double *x, *steer_q, *xs, *imu, *px, *py, *ps, *pn, *pe, *prog;  /* xs PX x chunks, imu 3 x chunks */
    const double *corners;       /* 4 x 2, row-major */
    /* what a drive records */
    double *trace;               /* rows of NF */
    long trace_cap, trace_n, mark_prev;  /* mark_prev: a contact's flag belongs on a sample before this drive */
    double *solve_ms;
    long ms_cap, ms_n, steps_done;
    double speed_before;         /* |v| before the last step, as the twin reports it */
    /* when a drive stops early */
    double pre_p, pre_t;         /* before a step: progress >= pre_p and time >= pre_t */
    long stop_on_brake;          /* after a solve that braked, before its step */
    double t0, post_t;           /* after a step: time - t0 >= post_t */
    double p0, ahead, hi, lo;    /* after a step, driven = progress - p0: |driven| >= ahead, > hi, < lo */
} rxr_loop;

long rxr_loop_size(void) { return (long)sizeof(rxr_loop); }

/* numpy's interp at one point (xp increasing, n >= 2), with its default left and right values */
static double np_interp(double x, const double *xp, const double *fp, long n) {
    if (isnan(x)) return x;
    if (x < xp[0]) return fp[0];
    if (x >= xp[n - 1]) return fp[n - 1];
    long lo = 0, hi = n - 1;  /* xp[lo] <= x < xp[hi] */
    while (hi - lo > 1) {
        long mid = lo + (hi - lo) / 2;
        if (xp[mid] <= x) lo = mid;
        else hi = mid;
    }
    if (xp[lo] == x) return fp[lo];
    double slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo]);
    double r = slope * (x - xp[lo]) + fp[lo];
    if (isnan(r)) {
        r = slope * (x - xp[lo + 1]) + fp[lo + 1];
        if (isnan(r) && fp[lo] == fp[lo + 1]) r = fp[lo];
    }
    return r;
}

static double np_maximum(double a, double b) { return (a >= b || isnan(a)) ? a : b; }
static double np_minimum(double a, double b) { return (a <= b || isnan(a)) ? a : b; }
static double wrap_pi(double a) { return np_mod(a + M_PI, 2 * M_PI) - M_PI; }
static double at(const rxr_loop *c, const double *table, double s) {
    return np_interp(np_mod(s, c->length), c->ts, table, c->m + 1);
}

static double now_ms(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

/* ---- the MPC ---------------------------------------------------------------------------------------------- */

/* (Xo, Uo) = the plan (X, U) moved one stage on, the last stage extrapolated, its first state x0 */
static void shift(const rxr_loop *c, const double *X, const double *U, const double *x0, double *Xo, double *Uo) {
    long N = c->N;
    memmove(Xo, X + NX, sizeof(double) * NX * N);
    memcpy(Xo + NX * N, X + NX * N, sizeof(double) * NX);
    memmove(Uo, U + NU, sizeof(double) * NU * (N - 1));
    memcpy(Uo + NU * (N - 1), U + NU * (N - 1), sizeof(double) * NU);
    Xo[NX * N] = Xo[NX * (N - 1)] + Xo[NX * (N - 1) + 3] * c->dt;
    memcpy(Xo, x0, sizeof(double) * NX);
}

static void stage_data(rxr_loop *c, const double *X, const double *x0) {
    for (long k = 0; k <= c->N; k++) {
        double sm = np_mod(X[NX * k], c->length);
        long n = c->m + 1;
        double kap = np_interp(sm, c->ts, c->kappa, n);
        double vref = c->speed_scaling * np_interp(sm, c->ts, c->vx, n);
        double nl = np_interp(sm, c->ts, c->dl, n) - c->margin;
        double nr = np_interp(sm, c->ts, c->dr, n) - c->margin;
        if (nl + nr < 0.05) {  /* a corridor narrower than nothing: keep its middle */
            double mid = 0.5 * (nl - nr);
            nl = mid + 0.025;
            nr = -mid + 0.025;
        }
        double vub = np_maximum(c->v_max, x0[3] + c->a_min * c->t[k]);
        double vlb = np_minimum(np_minimum(c->v_min, x0[3] + c->a_max * c->t[k]), vub);
        double *col = c->stage + NSTAGE * k;
        col[0] = kap; col[1] = vref; col[2] = nl; col[3] = nr; col[4] = vlb; col[5] = vub;
    }
}

/* One SQP iteration around (Xw, Uw) from x0: the new plan in (Xw, Uw), or 0 (left as it was) */
static int iterate(rxr_loop *c, const double *x0) {
    long N = c->N;
    for (long k = 0; k < N; k++) {
        memcpy(c->w_in + NZ * k, c->Xw + NX * k, sizeof(double) * NX);
        memcpy(c->w_in + NZ * k + NX, c->Uw + NU * k, sizeof(double) * NU);
    }
    memcpy(c->w_in + NZ * N, c->Xw + NX * N, sizeof(double) * NX);
    stage_data(c, c->Xw, x0);
    memcpy(c->x0, x0, sizeof(double) * NX);
    const double *arg[MAX_ARGS] = {c->w_in, c->x0, c->stage, c->weights};  /* the rest: the function's scratch */
    double *res[MAX_ARGS] = {c->h, c->g, c->a, c->lba, c->uba, c->lbx, c->ubx};
    if (c->qp_data(arg, res, c->qp_iw, c->qp_w, 0)) return 0;
    for (long i = 0; i < c->nw; i++)
        if (c->lbx[i] > c->ubx[i]) return 0;  /* crossed bounds: conic refuses them */
    for (long i = 0; i < c->na; i++)
        if (c->lba[i] > c->uba[i]) return 0;
    int iter = 0;
    int status = rxr_hpipm_solve(c->hp, c->h, c->g, c->a, c->lba, c->uba, c->lbx, c->ubx, c->w_in, c->w_sol, &iter);
    if (status != 0 && status != 2) return 0;
    for (long i = 0; i < c->nw; i++)
        if (!isfinite(c->w_sol[i])) return 0;
    for (long k = 0; k < N; k++) {
        memcpy(c->Xw + NX * k, c->w_sol + NZ * k, sizeof(double) * NX);
        memcpy(c->Uw + NU * k, c->w_sol + NZ * k + NX, sizeof(double) * NU);
    }
    memcpy(c->Xw + NX * N, c->w_sol + NZ * N, sizeof(double) * NX);
    return 1;
}

/* MPC.solve: x0 (modified: s made continuous with the plan) to the command (speed, steer, accel) */
static void mpc_solve(rxr_loop *c, double *x0, double *cmd) {
    double t_start = now_ms();
    long N = c->N, iters;
    if (!c->has_plan) {
        for (long k = 0; k <= N; k++) {
            memcpy(c->Xw + NX * k, x0, sizeof(double) * NX);
            c->Xw[NX * k] = x0[0] + x0[3] * c->dt * (double)k;
            c->Xw[NX * k + 2] = 0.0;
        }
        memset(c->Uw, 0, sizeof(double) * NU * N);
        iters = c->warmup;
    } else {
        double L = c->length, x1 = c->X[NX];
        x0[0] = x1 + np_mod(x0[0] - x1 + L / 2, L) - L / 2;
        shift(c, c->X, c->U, x0, c->Xw, c->Uw);
        iters = c->iterations;
    }
    int ok = 1;
    for (long i = 0; i < iters; i++)
        if (!iterate(c, x0)) {
            ok = 0;
            break;
        }
    c->solves++;
    if (ok) {
        memcpy(c->X, c->Xw, sizeof(double) * NX * (N + 1));
        memcpy(c->U, c->Uw, sizeof(double) * NU * N);
        c->u_writes++;
        c->has_plan = 1;
        c->shifts = 0;
        if (c->X[0] > 2 * c->length)
            for (long k = 0; k <= N; k++) c->X[NX * k] -= c->length;
    } else {
        c->failures++;
        c->shifts++;
        if (!c->has_plan || c->shifts > 10) {
            c->brakes++;
            c->has_plan = 0;
            if (c->ms_n < c->ms_cap) c->solve_ms[c->ms_n++] = now_ms() - t_start;
            cmd[0] = cmd[1] = cmd[2] = 0.0;
            return;
        }
        shift(c, c->X, c->U, x0, c->Xw, c->Uw);
        memcpy(c->X, c->Xw, sizeof(double) * NX * (N + 1));
        memcpy(c->U, c->Uw, sizeof(double) * NU * N);
        c->u_writes++;
    }
    if (c->ms_n < c->ms_cap) c->solve_ms[c->ms_n++] = now_ms() - t_start;
    long k = c->lookahead < N ? c->lookahead : N;
    cmd[0] = c->X[NX * k + 3];
    cmd[1] = c->X[NX + 4];
    cmd[2] = c->accel_ff * c->U[0];
}

/* ---- the simulator -------------------------------------------------------------------------------------- */

static void frenet_state(const rxr_loop *c, double *x0) {
    x0[0] = c->s;
    x0[1] = c->n;
    x0[2] = wrap_pi(c->x[2] - at(c, c->psi, c->s));
    x0[3] = c->x[3];
    x0[4] = c->x[6];
}

static void sample(rxr_loop *c, double s, double n, double vx, double vy, double e, double ax, double ay, double x,
                   double y, double yaw, double delta, int collided, double laps, double ay_c) {
    if (c->trace_n >= c->trace_cap) return;
    double ce = cos(e), se = sin(e);
    double *r = c->trace + NF * c->trace_n++;
    r[0] = (double)c->t_chunks * c->chunk_s; r[1] = s; r[2] = n; r[3] = vx * ce - vy * se; r[4] = vx * se + vy * ce;
    r[5] = e; r[6] = ax; r[7] = ay; r[8] = x; r[9] = y; r[10] = yaw; r[11] = vx; r[12] = delta;
    r[13] = collided ? 1.0 : 0.0; r[14] = laps; r[15] = ay_c;
}

static void sample_chunk(rxr_loop *c, long j, int collided) {
    const double *xj = c->xs + PX * j, *ij = c->imu + 3 * j;
    sample(c, c->ps[j], c->pn[j], xj[3], xj[4], c->pe[j], ij[0], ij[1], xj[0], xj[1], xj[2], xj[6], collided,
           c->prog[j] / c->length, ij[2]);
}

static void take_chunk(rxr_loop *c, long k) {
    memcpy(c->x, c->xs + PX * k, sizeof(double) * PX);
    c->s = c->ps[k];
    c->n = c->pn[k];
    c->progress = c->prog[k];
}

/* Simulator.step: 1 while the car drives on, 0 once it hit a wall or blew up ("stop" contacts) */
static int sim_step(rxr_loop *c, double v_cmd, double delta_cmd, double a_ff, int record) {
    long C = c->chunks;
    if (c->collided) {
        c->t_chunks += C;
        return 0;
    }
    if (c->steer_d > 0) {  /* the race stack's steering delay: the command from steer_d periods ago */
        double out = c->steer_q[0];
        memmove(c->steer_q, c->steer_q + 1, sizeof(double) * (c->steer_d - 1));
        c->steer_q[c->steer_d - 1] = delta_cmd;
        delta_cmd = out;
    }
    double u[3] = {v_cmd, delta_cmd, a_ff};
    const double *arg[MAX_ARGS] = {c->x, u};
    double *res[MAX_ARGS] = {c->xs, c->imu};
    int bad = c->plant(arg, res, c->pl_iw, c->pl_w, 0) != 0;
    for (long i = 0; i < PX * C && !bad; i++)
        if (!isfinite(c->xs[i])) bad = 1;
    if (bad) {  /* a numerical blow-up counts as a crash */
        c->collided = 1;
        c->contacts++;
        c->x[3] = c->x[4] = c->x[5] = 0.0;
        c->t_chunks += C;
        return 0;
    }
    for (long j = 0; j < C; j++) {
        c->px[j] = c->xs[PX * j];
        c->py[j] = c->xs[PX * j + 1];
    }
    rxr_project(c->tx, c->ty, c->ts, c->m, c->length, c->px, c->py, C, c->s, c->proj_w, c->ps, c->pn);
    double L = c->length, prev = c->s, cum = 0.0;
    long first_hit = C;
    for (long j = 0; j < C; j++) {
        double sj = c->ps[j], nj = c->pn[j];
        double e = wrap_pi(c->xs[PX * j + 2] - at(c, c->psi, sj));
        c->pe[j] = e;
        double co = cos(e), sn = sin(e);
        double left = at(c, c->dl, sj), right = at(c, c->dr, sj);
        int hit = 0;
        for (int q = 0; q < 4; q++) {
            double cn = nj + c->corners[2 * q] * sn + c->corners[2 * q + 1] * co;
            if (cn > left || cn < -right) hit = 1;
        }
        if (hit && first_hit == C) first_hit = j;
        double ds = np_mod(sj - prev + L / 2, L) - L / 2;
        prev = sj;
        cum += ds;
        c->prog[j] = c->progress + cum;
    }
    if (c->halt) {  /* the F1TENTH rule: at a contact the car halts where it last stood free */
        long free_ = first_hit;
        for (long j = 0; j < free_; j++) {
            c->t_chunks++;
            if (record && c->t_chunks % c->sample_every == 0) sample_chunk(c, j, 0);
        }
        if (free_ == C) {
            take_chunk(c, C - 1);
            c->touching = 0;
            return 1;
        }
        if (free_ > 0) take_chunk(c, free_ - 1);
        c->x[3] = c->x[4] = c->x[5] = c->x[6] = 0.0;
        if (!c->touching) c->contacts++;
        c->touching = 1;
        double e0 = wrap_pi(c->x[2] - at(c, c->psi, c->s));
        for (long j = 0; j < C - free_; j++) {
            c->t_chunks++;
            c->contact_s += c->chunk_s;
            if (record && c->t_chunks % c->sample_every == 0)
                sample(c, c->s, c->n, 0.0, 0.0, e0, 0.0, 0.0, c->x[0], c->x[1], c->x[2], 0.0, 1, c->progress / L, 0.0);
        }
        return 1;
    }
    for (long j = 0; j < C; j++) {
        c->t_chunks++;
        if (record && c->t_chunks % c->sample_every == 0) sample_chunk(c, j, j >= first_hit);
        if (j == first_hit) break;
    }
    take_chunk(c, first_hit < C - 1 ? first_hit : C - 1);
    if (first_hit < C) {
        if (record) {  /* the contact marks the last sample, wherever it was taken */
            if (c->trace_n > 0) c->trace[NF * (c->trace_n - 1) + 13] = 1.0;
            else c->mark_prev = 1;
        }
        c->collided = 1;
        c->x[3] = c->x[4] = c->x[5] = 0.0;
        c->t_chunks += C - 1 - first_hit;
        return 0;
    }
    return 1;
}

/* Up to `steps` control periods, samples from period `record_from` on; returns why it ended (RUN_*), the
 * periods driven in steps_done. */
int rxr_drive(rxr_loop *c, long steps, long record_from) {
    double x0[NX], cmd[3];
    for (long k = 0; k < steps; k++) {
        c->steps_done = k;
        if (c->progress >= c->pre_p && (double)c->t_chunks * c->chunk_s >= c->pre_t) return RUN_PRE;
        c->speed_before = hypot(c->x[3], c->x[4]);
        frenet_state(c, x0);
        mpc_solve(c, x0, cmd);
        if (c->stop_on_brake && c->brakes > 0) return RUN_BRAKE;
        c->steps_done = k + 1;
        if (!sim_step(c, cmd[0], cmd[1], cmd[2], k >= record_from)) return RUN_STEP_FALSE;
        if ((double)c->t_chunks * c->chunk_s - c->t0 >= c->post_t) return RUN_TIME;
        double driven = c->progress - c->p0;
        if (driven > c->hi) return RUN_HI;
        if (driven < c->lo) return RUN_LO;
        if (fabs(driven) >= c->ahead) return RUN_AHEAD;
    }
    c->steps_done = steps;
    return RUN_ALL;
}

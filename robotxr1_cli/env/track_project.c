/* Points projected onto a track's raceline near a guess: the simulator's Frenet odometry, in C.
 *
 * The same operations, in the same order, as Track.cartesian_to_frenet with one scalar guess and its
 * _refine (robotxr1_cli/env/tracks.py), so the results are equal to the last bit (a test compares them):
 * the candidates are the 2w+1 table points around the guess's nearest index, wrapped around the lap; the
 * nearest one by squared distance (the first of equals; the first NaN, as numpy's argmin); then the point's
 * projection on the segment before it and the one after, the after segment taken only where strictly nearer;
 * s wrapped into [0, length) as numpy's mod does. Built without contraction into fused multiply-adds.
 */
#include <math.h>

/* numpy's float remainder for a positive divisor: the sign of the divisor, +0.0 for an exact multiple */
static double np_mod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0) != (m < 0)) m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

/* tx, ty, ts: the raceline table (m + 1 rows, the last repeating the first); x, y: n points; guess: s;
 * w: the half window in table points. Writes s_out, n_out (NaN where no segment is nearer). */
void rxr_project(const double *tx, const double *ty, const double *ts, long m, double length, const double *x,
                 const double *y, long n, double guess, long w, double *s_out, double *n_out) {
    double k0f = nearbyint(np_mod(guess, length) / length * (double)m);  /* round half to even, as np.round */
    long k0 = (long)k0f;
    for (long i = 0; i < n; i++) {
        double xi = x[i], yi = y[i];
        long best_k = -1;
        double best_d2 = 0.0;
        for (long j = -w; j <= w; j++) {
            long c = ((k0 + j) % m + m) % m;
            double ddx = tx[c] - xi, ddy = ty[c] - yi;
            double d2 = ddx * ddx + ddy * ddy;
            if (isnan(d2)) {  /* numpy's argmin stops at the first NaN */
                best_k = c;
                break;
            }
            if (best_k < 0 || d2 < best_d2) {
                best_k = c;
                best_d2 = d2;
            }
        }
        double s_i = NAN, n_i = NAN, best = INFINITY;
        long ab[2] = {((best_k - 1) % m + m) % m, best_k};
        for (int q = 0; q < 2; q++) {
            long a = ab[q];
            double px = tx[a], py = ty[a];
            double dx = tx[a + 1] - px, dy = ty[a + 1] - py;
            double seg2 = dx * dx + dy * dy;
            if (seg2 <= 0.0) continue;  /* a repeated table point: no segment to project on */
            double t = ((xi - px) * dx + (yi - py) * dy) / seg2;
            if (0.0 > t) t = 0.0;  /* Python's max(t, 0.0) then min(t, 1.0): a NaN stays NaN */
            if (1.0 < t) t = 1.0;
            double ex = xi - (px + t * dx), ey = yi - (py + t * dy);
            double d2 = ex * ex + ey * ey;
            if (d2 < best) {
                best = d2;
                s_i = ts[a] + t * (ts[a + 1] - ts[a]);
                n_i = (dx * ey - dy * ex) / sqrt(seg2);
            }
        }
        s_out[i] = np_mod(s_i, length);
        n_out[i] = n_i;
    }
}

/* Test-vector driver of a generated kernel (no Zenoh): the agent's step and plant driven by
 * recorded neighbour inputs, every state written out. Used to check the C kernel against the
 * Python step (tests/test_c_kernel.py) on this machine and under qemu-arm (docs/embedded.md).
 *
 *   cornet_harness VECTORS OUT
 *
 * VECTORS, little-endian, per step k = 0, 1, ...: int32 count, then count float64 weights,
 * then count * CORNET_P2 float64 neighbour values r_j[k - delay]; count = -1: the step is
 * not executed (predict with u held, plant actuated with it).
 * OUT, per step: z[k] (before the advance), u[k], yhat[k], r[k], x[k], w[k] as float64. */
#include <stdio.h>
#include <stdint.h>
#include "cornet_kernel.h"

static cornet_step_t st;
static cornet_plant_t pl;
static double weights[CORNET_NMAX], r_nb[CORNET_NMAX * CORNET_DIM(CORNET_P2)];
static double ys[CORNET_DIM(CORNET_P1)], yd[CORNET_DIM(CORNET_P2)];

static int put(FILE *f, const double *v, int n)
{
    return (int)fwrite(v, sizeof(double), (size_t)n, f) == n ? 0 : -1;
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: cornet_harness VECTORS OUT\n");
        return 2;
    }
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    if (!in || !out) {
        fprintf(stderr, "cornet_harness: cannot open %s or %s\n", argv[1], argv[2]);
        return 2;
    }
    cornet_step_init(&st);
    cornet_plant_init(&pl);
    int32_t count;
    int64_t k = 0;
    while (fread(&count, sizeof count, 1, in) == 1) {
        if (count > CORNET_NMAX || count < -1) {
            fprintf(stderr, "cornet_harness: step %lld: count %d out of range\n", (long long)k, (int)count);
            return 2;
        }
        if (count >= 0 && (fread(weights, sizeof(double), (size_t)count, in) != (size_t)count
                           || fread(r_nb, sizeof(double), (size_t)count * CORNET_P2, in)
                                  != (size_t)count * CORNET_P2)) {
            fprintf(stderr, "cornet_harness: step %lld: vectors cut short\n", (long long)k);
            return 2;
        }
        if (count < 0) {
            cornet_predict(&st);
        } else {
            cornet_plant_measure(&pl, ys, yd);
            cornet_observe(&st, k, ys, yd);
        }
        if (put(out, st.z, CORNET_NZ) || put(out, st.u, CORNET_M) || put(out, st.yhat, CORNET_P2)
            || put(out, st.r, CORNET_P2) || put(out, pl.x, CORNET_N) || put(out, pl.w, CORNET_Q))
            return 3;
        if (count >= 0 && cornet_advance(&st, count, weights, r_nb) != 0) {
            fprintf(stderr, "cornet_harness: step %lld: in-degree not prepared\n", (long long)k);
            return 4;
        }
        cornet_plant_actuate(&pl, st.u);
        k++;
    }
    fclose(out);
    fclose(in);
    return 0;
}

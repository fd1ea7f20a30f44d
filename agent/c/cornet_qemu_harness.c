/* The test-vector harness (cornet_harness.c's loop) for a Cortex-M4 build run under qemu-arm
 * user mode: no C library, Linux EABI system calls (open, read, write, exit) made directly.
 * Built by coordinator/c_build.py `cross_harness` with
 *   arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -ffreestanding -nostdlib
 * qemu-arm's linux-user mode has no M-profile memory map, so it runs this Thumb-2 / VFPv4-SP
 * code on its default CPU; the double arithmetic is libgcc's soft-float, as on the M4. */
#include <stddef.h>
#include <stdint.h>
#include <stddef.h>
static long sc3(long n, long a, long b, long c) {
    register long r0 __asm__("r0") = a; register long r1 __asm__("r1") = b;
    register long r2 __asm__("r2") = c; register long r7 __asm__("r7") = n;
    __asm__ volatile("svc #0" : "+r"(r0) : "r"(r1), "r"(r2), "r"(r7) : "memory");
    return r0;
}
long sys_read(int fd, void *p, size_t n) { return sc3(3, fd, (long)p, (long)n); }
long sys_write(int fd, const void *p, size_t n) { return sc3(4, fd, (long)p, (long)n); }
long sys_open(const char *path, int flags, int mode) { return sc3(5, (long)path, flags, mode); }
void sys_exit(int code) { sc3(1, code, 0, 0); for (;;) {} }

#include "cornet_kernel.h"
static cornet_step_t st; static cornet_plant_t pl;
static double weights[CORNET_NMAX], r_nb[CORNET_NMAX * CORNET_DIM(CORNET_P2)];
static double ys[CORNET_DIM(CORNET_P1)], yd[CORNET_DIM(CORNET_P2)];
static int rd(int fd, void *p, size_t n) { char *c = p; while (n) { long r = sys_read(fd, c, n); if (r <= 0) return -1; c += r; n -= (size_t)r; } return 0; }
static void wr(int fd, const void *p, size_t n) { if (n) sys_write(fd, p, n); }
void *memset(void *d, int v, size_t n) { unsigned char *p = d; while (n--) *p++ = (unsigned char)v; return d; }
void *memcpy(void *d, const void *s, size_t n) { unsigned char *p = d; const unsigned char *q = s; while (n--) *p++ = *q++; return d; }
int main_(int argc, char **argv) {
    if (argc != 3) return 2;
    int in = (int)sys_open(argv[1], 0, 0), out = (int)sys_open(argv[2], 01 | 0100 | 01000, 0644);
    if (in < 0 || out < 0) return 2;
    cornet_step_init(&st); cornet_plant_init(&pl);
    int32_t count; int64_t k = 0;
    while (rd(in, &count, 4) == 0) {
        if (count > CORNET_NMAX || count < -1) return 2;
        if (count >= 0 && (rd(in, weights, 8 * (size_t)count) || rd(in, r_nb, 8 * (size_t)count * CORNET_P2))) return 2;
        if (count < 0) cornet_predict(&st); else { cornet_plant_measure(&pl, ys, yd); cornet_observe(&st, k, ys, yd); }
        wr(out, st.z, 8 * CORNET_NZ); wr(out, st.u, 8 * CORNET_M); wr(out, st.yhat, 8 * CORNET_P2);
        wr(out, st.r, 8 * CORNET_P2); wr(out, pl.x, 8 * CORNET_N); wr(out, pl.w, 8 * CORNET_Q);
        if (count >= 0 && cornet_advance(&st, count, weights, r_nb) != 0) return 4;
        cornet_plant_actuate(&pl, st.u); k++;
    }
    return 0;
}
__attribute__((naked, noreturn)) void _start(void) {
    __asm__ volatile("ldr r0, [sp]\n add r1, sp, #4\n bl main_\n bl sys_exit\n");
}

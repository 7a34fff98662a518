/* This machine's f64 AVX2 compute peaks, per thread and on every core (the
 * roofline in docs/performance.md): independent chains of vector adds and multiplies (no fused multiply-adds:
 * rheotouch's kernels use none), of square roots and of divisions, so that each figure is
 * the throughput, not the latency.
 *
 *     cc -O2 -mavx2 -pthread scripts/fp_peak.c -o /tmp/fp_peak && /tmp/fp_peak [threads]
 *
 * Prints GFLOP/s (adds and multiplies) and G lanes/s (square roots, divisions), total over
 * the threads. Not run by CI. */
#include <immintrin.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define N 200000000L

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

/* 4 add and 4 multiply chains: 32 flops per iteration, N / 8 iterations. */
static void *add_mul(void *out) {
    __m256d a0 = _mm256_set1_pd(1.0), a1 = a0, a2 = a0, a3 = a0;
    __m256d m0 = a0, m1 = a0, m2 = a0, m3 = a0;
    const __m256d x = _mm256_set1_pd(1.0000001), y = _mm256_set1_pd(0.9999999);
    for (long i = 0; i < N / 8; i++) {
        a0 = _mm256_add_pd(a0, x); a1 = _mm256_add_pd(a1, x);
        a2 = _mm256_add_pd(a2, x); a3 = _mm256_add_pd(a3, x);
        m0 = _mm256_mul_pd(m0, y); m1 = _mm256_mul_pd(m1, y);
        m2 = _mm256_mul_pd(m2, y); m3 = _mm256_mul_pd(m3, y);
    }
    __m256d s = _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(a0, a1), _mm256_add_pd(a2, a3)),
                              _mm256_add_pd(_mm256_add_pd(m0, m1), _mm256_add_pd(m2, m3)));
    _mm256_storeu_pd(out, s);
    return 0;
}

/* 4 independent square roots (or divisions) of 4 lanes per iteration, N / 64 iterations;
 * the inputs move by an add each so that nothing is hoisted. */
#define ROOTS(NAME, OP)                                                                   \
    static void *NAME(void *out) {                                                        \
        __m256d a0 = _mm256_set1_pd(2.0), a1 = _mm256_set1_pd(3.0);                      \
        __m256d a2 = _mm256_set1_pd(5.0), a3 = _mm256_set1_pd(7.0);                      \
        const __m256d b = _mm256_set1_pd(1.5), e = _mm256_set1_pd(1e-9);                 \
        __m256d s = _mm256_setzero_pd();                                                  \
        for (long i = 0; i < N / 64; i++) {                                               \
            s = _mm256_add_pd(s, _mm256_add_pd(_mm256_add_pd(OP(a0), OP(a1)),             \
                                               _mm256_add_pd(OP(a2), OP(a3))));           \
            a0 = _mm256_add_pd(a0, e); a1 = _mm256_add_pd(a1, e);                         \
            a2 = _mm256_add_pd(a2, e); a3 = _mm256_add_pd(a3, e);                         \
        }                                                                                 \
        (void)b;                                                                          \
        _mm256_storeu_pd(out, s);                                                         \
        return 0;                                                                         \
    }
#define SQRT(a) _mm256_sqrt_pd(a)
#define DIV(a) _mm256_div_pd(b, a)
ROOTS(roots, SQRT)
ROOTS(divisions, DIV)

static void run(const char *name, void *(*f)(void *), double work, int threads) {
    pthread_t t[64];
    double out[64][4];
    double t0 = now();
    for (int i = 0; i < threads; i++) pthread_create(&t[i], 0, f, out[i]);
    for (int i = 0; i < threads; i++) pthread_join(t[i], 0);
    double dt = now() - t0;
    printf("%-28s threads %d: %6.2f G/s\n", name, threads, work * threads / dt / 1e9);
}

int main(int argc, char **argv) {
    int most = argc > 1 ? atoi(argv[1]) : 2;
    if (most < 1 || most > 64) most = 2;
    for (int th = 1; th <= most; th *= 2) {
        run("add + multiply (GFLOP/s)", add_mul, (double)N * 4, th);
        run("square root (G lanes/s)", roots, (double)N / 64 * 16, th);
        run("division (G lanes/s)", divisions, (double)N / 64 * 16, th);
    }
    return 0;
}

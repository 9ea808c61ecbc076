/* Arithmetic self-test of a C target's double routines (rover toolkit, docs/numerics.md).
 *
 * Why the same file on both sides: the host (x86-64 SSE2, IEEE in hardware) and the emulated
 * Cortex-M compile exactly these expressions; on the M-profile cores the compiler turns each one
 * into the run-time ABI call the generated float64 code makes (__aeabi_dadd, __aeabi_dcmplt,
 * __aeabi_d2iz, ...), so comparing the two outputs op by op is comparing the target's soft-float
 * library with IEEE-754. Records are (op, a, b) as 64-bit words; the result is one 64-bit word
 * (double or float bits, a 0/1 comparison, or an integer).
 *
 * Host: binary records on stdin, results on stdout. Target (ROVER_SELFTEST_MCU): records at
 * 0x60000000 (count first), results at 0x70000000, both mapped by the emulator only.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#if defined(__arm__)
uint64_t __aeabi_drsub(uint64_t a, uint64_t b); /* b - a: the run-time ABI's reverse subtract */
#endif

uint64_t selftest_op(uint32_t op, uint64_t a, uint64_t b);

uint64_t selftest_op(uint32_t op, uint64_t a, uint64_t b)
{
    double x, y, r = 0.0;
    float f;
    uint64_t out = 0u;
    uint32_t u32;
    memcpy(&x, &a, sizeof x);
    memcpy(&y, &b, sizeof y);
    switch (op) {
    case 0: r = x + y; break;
    case 1: r = x - y; break;
    case 2: r = x * y; break;
    case 3: r = x / y; break;
    case 4:
#if defined(__arm__)
        return __aeabi_drsub(a, b);
#else
        r = y - x;
        break;
#endif
    case 5: return x == y;
    case 6: return x < y;
    case 7: return x <= y;
    case 8: return x > y;
    case 9: return x >= y;
    case 10: return isunordered(x, y) ? 1u : 0u;
    case 11: return (uint64_t)(int64_t)(int32_t)x; /* operands are in range: no undefined behaviour */
    case 12: return (uint64_t)(uint32_t)x;
    case 13: return (uint64_t)(int64_t)x;
    case 14: return (uint64_t)x;
    case 15: r = (double)(int32_t)(uint32_t)a; break;
    case 16: r = (double)(uint32_t)a; break;
    case 17: r = (double)(int64_t)a; break;
    case 18: r = (double)a; break;
    case 19:
        u32 = (uint32_t)a;
        memcpy(&f, &u32, sizeof f);
        r = (double)f;
        break;
    case 20:
        f = (float)x;
        memcpy(&u32, &f, sizeof u32);
        return u32;
    default: return 0xdeadbeefu;
    }
    memcpy(&out, &r, sizeof out);
    return out;
}

#if defined(ROVER_SELFTEST_MCU)
#define SELFTEST_IN ((const volatile uint64_t *)0x60000000u)
#define SELFTEST_OUT ((volatile uint64_t *)0x70000000u)

int main(void)
{
    uint32_t i, n = (uint32_t)SELFTEST_IN[0];
    for (i = 0; i < n; i++) {
        SELFTEST_OUT[i] = selftest_op((uint32_t)SELFTEST_IN[1 + 3 * i], SELFTEST_IN[2 + 3 * i], SELFTEST_IN[3 + 3 * i]);
    }
    return 0;
}
#else
#include <stdio.h>

int main(void)
{
    uint64_t rec[3], res;
    while (fread(rec, sizeof rec[0], 3, stdin) == 3) {
        res = selftest_op((uint32_t)rec[0], rec[1], rec[2]);
        if (fwrite(&res, sizeof res, 1, stdout) != 1) {
            return 1;
        }
    }
    return 0;
}
#endif

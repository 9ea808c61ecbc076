/* Correctly rounded IEEE-754 binary64 addition and subtraction in portable C99 (rover toolkit).
 *
 * Why this file exists: on a core without a double-precision FPU (Cortex-M0/M3, and the M4F,
 * whose FPU is single precision) every double '+' and '-' is a call to __aeabi_dadd/__aeabi_dsub.
 * libgcc's hand-written Thumb-2 version misrounds some subtractions whose exponents differ by 33
 * (it rounds on the sticky bit instead of the round bit; docs/numerics.md, issue 25), so the
 * firmware would not give the bits the host and neat-python give. Linked before libgcc, the
 * definitions below replace it. Written from the IEEE-754 definition of addition (exact sum,
 * then one rounding to nearest, ties to even); it shares no code with libgcc or compiler-rt.
 *
 * Also here, because on the M4F libgcc keeps them in the same archive member as the add/sub (so
 * pulling one of them in would clash with ours): int32/uint32/int64/uint64 -> double and
 * float -> double conversions. All of them take and return IEEE bit patterns in integer
 * registers (uint32_t/uint64_t), which is the base AAPCS the run-time ABI prescribes for these
 * helpers whatever -mfloat-abi says.
 *
 * NaN results (IEEE leaves sign and payload open; the toolkit compares every NaN equal):
 *   - a NaN operand is returned quieted (first operand first), payload and sign kept, which is
 *     what x86-64 SSE and libgcc do;
 *   - an invalid operation (inf - inf) gives 0x7ff8000000000000, libgcc's and the portable
 *     math's canonical NaN (x86-64 gives 0xfff8000000000000: same class, other sign).
 * Signed zeros: x - x = +0, (-0) + (-0) = -0, (+0) + (-0) = +0 (round to nearest).
 *
 * The exported names exist only where double arithmetic is in software (ARM without a
 * double-precision FPU); elsewhere, e.g. on the host, the file only defines the rover_* functions
 * the toolkit's tests call. No double arithmetic appears in this file.
 *
 * How it gets linked: the generated portable_math.h carries a copy of this file (for ARM without
 * a double-precision FPU), so building the float64 controller is enough; compiling this file on
 * its own as well (an Arduino sketch folder does) is harmless, because every definition is weak
 * under gcc/clang and the text is include-guarded. Weak definitions still keep libgcc's members out: the linker extracts an archive
 * member only for a symbol that is undefined. Define ROVER_LIBGCC_DOUBLE when compiling the
 * controller to keep the toolchain's routines instead.
 */
#ifndef ROVER_SOFTDOUBLE_C
#define ROVER_SOFTDOUBLE_C
#include <stdint.h>

#if defined(__GNUC__)
#define RSD_API __attribute__((weak))
#else
#define RSD_API
#endif

uint64_t rover_dadd_bits(uint64_t a, uint64_t b);
uint64_t rover_dsub_bits(uint64_t a, uint64_t b);
uint64_t rover_i2d_bits(int32_t v);
uint64_t rover_ui2d_bits(uint32_t v);
uint64_t rover_l2d_bits(int64_t v);
uint64_t rover_ul2d_bits(uint64_t v);
uint64_t rover_f2d_bits(uint32_t f);

#define RSD_SIGN 0x8000000000000000ull
#define RSD_EXP 0x7ff0000000000000ull
#define RSD_FRAC 0x000fffffffffffffull
#define RSD_QUIET 0x0008000000000000ull
#define RSD_DEFAULT_NAN 0x7ff8000000000000ull
/* working significand: the implicit bit at bit 61, 9 bits below the last kept bit (round bit at
 * bit 8, then 8 bits whose lowest collects the sticky OR of everything shifted out) */
#define RSD_G 9
#define RSD_TOP (1ull << (52 + RSD_G))

static int rsd_clz64(uint64_t x) /* x != 0 */
{
#if defined(__GNUC__) && !defined(ROVER_SOFTDOUBLE_PORTABLE_CLZ) /* gcc, clang: the core's clz instruction */
    return __builtin_clzll(x);
#else
    int n = 0;
    if ((x >> 32) == 0u) { n += 32; x <<= 32; }
    if ((x >> 48) == 0u) { n += 16; x <<= 16; }
    if ((x >> 56) == 0u) { n += 8; x <<= 8; }
    if ((x >> 60) == 0u) { n += 4; x <<= 4; }
    if ((x >> 62) == 0u) { n += 2; x <<= 2; }
    if ((x >> 63) == 0u) { n += 1; }
    return n;
#endif
}

/* Round sign * m * 2^(e - 1075 - RSD_G) to binary64, m < 2^63, e >= 1; m's implicit bit (if
 * normal) at bit 52 + RSD_G. When m < RSD_TOP, e must be 1 (subnormal range). */
static uint64_t rsd_round_pack(uint64_t sign, int e, uint64_t m)
{
    /* to nearest, ties to even: adding half - 1 plus the last kept bit carries into the kept bits
     * exactly when the discarded part is above half, or is half and the kept part is odd */
    uint64_t q = (m + ((1ull << (RSD_G - 1)) - 1u) + ((m >> RSD_G) & 1u)) >> RSD_G;
    /* (e - 1) << 52 plus q (implicit bit at 52) is the encoding; a carry out of the rounding or a
     * subnormal that rounds up to 2^-1022 lands in the exponent field by itself. */
    uint64_t r = ((uint64_t)(e - 1) << 52) + q;
    if (r >= RSD_EXP) {
        return sign | RSD_EXP; /* overflow: round to nearest gives infinity */
    }
    return sign | r;
}

/* m >> d with the bits shifted out ORed into bit 0 (sticky), 0 < d < 64, on 32-bit halves: a
 * generic 64-bit variable shift costs a 32-bit core twice as much */
static uint64_t rsd_shr_sticky(uint64_t m, int d)
{
    uint32_t hi = (uint32_t)(m >> 32), lo = (uint32_t)m, lost;
    if (d < 32) {
        lost = lo << (32 - d);
        lo = (lo >> d) | (hi << (32 - d));
        hi >>= d;
    } else if (d == 32) {
        lost = lo;
        lo = hi;
        hi = 0u;
    } else {
        lost = lo | (hi << (64 - d));
        lo = hi >> (d - 32);
        hi = 0u;
    }
    return ((uint64_t)hi << 32) | lo | (lost != 0u ? 1u : 0u);
}

/* a + b when a or b is a zero, an infinity or a NaN (aa, ab: the magnitudes) */
static uint64_t rsd_add_special(uint64_t a, uint64_t b, uint64_t aa, uint64_t ab)
{
    if (aa > RSD_EXP || ab > RSD_EXP) { /* NaN in: the first NaN operand, quieted */
        return (aa > RSD_EXP ? a : b) | RSD_QUIET;
    }
    if (aa == RSD_EXP) {
        if (ab == RSD_EXP && a != b) {
            return RSD_DEFAULT_NAN; /* inf + (-inf) */
        }
        return a;
    }
    if (ab == RSD_EXP) {
        return b;
    }
    if (aa == 0u) {
        return ab == 0u ? (a & b) : b; /* +0 + -0 = +0, -0 + -0 = -0; 0 + b = b exactly */
    }
    return a; /* b is a zero */
}

static uint64_t rsd_add(uint64_t a, uint64_t b)
{
    uint64_t aa = a & ~RSD_SIGN, ab = b & ~RSD_SIGN;
    uint64_t ma, mb, m;
    int ea, eb, d;
    if (aa - 1u >= RSD_EXP - 1u || ab - 1u >= RSD_EXP - 1u) { /* a zero, infinity or NaN (0 - 1 wraps) */
        return rsd_add_special(a, b, aa, ab);
    }
    if (ab > aa) { /* |a| >= |b| from here on */
        uint64_t t = a; a = b; b = t;
        t = aa; aa = ab; ab = t;
    }
    ea = (int)(aa >> 52);
    eb = (int)(ab >> 52);
    ma = ((aa & RSD_FRAC) | (1ull << 52)) << RSD_G;
    mb = ((ab & RSD_FRAC) | (1ull << 52)) << RSD_G;
    if (eb == 0) { /* subnormal b (and a, if it is subnormal too): no implicit bit, exponent 1 */
        mb = ab << RSD_G;
        eb = 1;
        if (ea == 0) {
            ma = aa << RSD_G;
            ea = 1;
        }
    }
    d = ea - eb;
    if (d >= 64) {
        mb = 1u; /* b != 0: only its sticky bit is left */
    } else if (d > 0) {
        mb = rsd_shr_sticky(mb, d);
    }
    if ((int64_t)(a ^ b) >= 0) { /* same signs */
        m = ma + mb;
        if (m >= (RSD_TOP << 1)) { /* carry: one more bit to the right, keeping the sticky */
            m = (m >> 1) | (m & 1u);
            ea += 1;
        }
        return rsd_round_pack(a & RSD_SIGN, ea, m);
    }
    m = ma - mb;
    if (m == 0u) {
        return 0u; /* exact cancellation: +0 in round to nearest */
    }
    /* normalise: the implicit bit back to bit 52 + RSD_G, but not below the subnormal exponent.
     * A left shift of more than one bit only happens for d <= 1, where no bit was lost. */
    d = rsd_clz64(m) - (63 - 52 - RSD_G);
    if (d > ea - 1) {
        d = ea - 1;
    }
    if (d == 1) { /* the usual case (a gap of 2 or more): one bit */
        m <<= 1;
        ea -= 1;
    } else if (d > 0) {
        m <<= d;
        ea -= d;
    }
    return rsd_round_pack(a & RSD_SIGN, ea, m);
}

static uint64_t rsd_dsub(uint64_t a, uint64_t b)
{
    if ((b & ~RSD_SIGN) > RSD_EXP) { /* a NaN b keeps its sign: subtraction does not negate it */
        return (a & ~RSD_SIGN) > RSD_EXP ? (a | RSD_QUIET) : (b | RSD_QUIET);
    }
    return rsd_add(a, b ^ RSD_SIGN);
}

/* |v| (any 64-bit magnitude) to binary64 with the given sign, rounded to nearest even */
static uint64_t rsd_from_u64(uint64_t sign, uint64_t v)
{
    int lz;
    uint64_t m;
    if (v == 0u) {
        return sign;
    }
    lz = rsd_clz64(v);
    /* value = v = m * 2^(e - 1075 - RSD_G) with m's top bit at 52 + RSD_G: for lz >= 2 shift left,
     * else shift right keeping a sticky bit */
    if (lz >= 63 - 52 - RSD_G) {
        m = v << (lz - (63 - 52 - RSD_G));
    } else {
        int s = (63 - 52 - RSD_G) - lz;
        m = (v >> s) | ((v & ((1ull << s) - 1u)) != 0u ? 1u : 0u);
    }
    return rsd_round_pack(sign, 1075 + 63 - lz - 52, m);
}

static uint64_t rsd_i2d(int32_t v)
{
    return v < 0 ? rsd_from_u64(RSD_SIGN, (uint64_t)(-(int64_t)v)) : rsd_from_u64(0u, (uint64_t)v);
}

static uint64_t rsd_ui2d(uint32_t v)
{
    return rsd_from_u64(0u, v);
}

static uint64_t rsd_l2d(int64_t v)
{
    return v < 0 ? rsd_from_u64(RSD_SIGN, 0u - (uint64_t)v) : rsd_from_u64(0u, (uint64_t)v);
}

static uint64_t rsd_ul2d(uint64_t v)
{
    return rsd_from_u64(0u, v);
}

static uint64_t rsd_f2d(uint32_t f)
{
    uint64_t sign = (uint64_t)(f >> 31) << 63;
    uint32_t e = (f >> 23) & 0xffu;
    uint64_t frac = f & 0x7fffffu;
    if (e == 0xffu) { /* inf, or NaN quieted with its payload kept */
        return sign | RSD_EXP | (frac << 29) | (frac != 0u ? RSD_QUIET : 0u);
    }
    if (e == 0u) {
        int lz;
        if (frac == 0u) {
            return sign;
        }
        lz = rsd_clz64(frac) - 40; /* bring the leading bit to bit 23: exact, always normal */
        return sign | ((uint64_t)(1023 - 126 - lz) << 52) | (((frac << lz) & 0x7fffffu) << 29);
    }
    return sign | ((uint64_t)(e + 1023 - 127) << 52) | (frac << 29);
}

/* the toolkit's names (its host tests call these) */
RSD_API uint64_t rover_dadd_bits(uint64_t a, uint64_t b) { return rsd_add(a, b); }
RSD_API uint64_t rover_dsub_bits(uint64_t a, uint64_t b) { return rsd_dsub(a, b); }
RSD_API uint64_t rover_i2d_bits(int32_t v) { return rsd_i2d(v); }
RSD_API uint64_t rover_ui2d_bits(uint32_t v) { return rsd_ui2d(v); }
RSD_API uint64_t rover_l2d_bits(int64_t v) { return rsd_l2d(v); }
RSD_API uint64_t rover_ul2d_bits(uint64_t v) { return rsd_ul2d(v); }
RSD_API uint64_t rover_f2d_bits(uint32_t f) { return rsd_f2d(f); }

#if defined(__arm__) && (!defined(__ARM_FP) || !(__ARM_FP & 8)) && !defined(ROVER_SOFTDOUBLE_NO_EXPORT)
/* The run-time ABI names (and GCC's libcall names, its aliases in libgcc) for this core. */
uint64_t __aeabi_dadd(uint64_t a, uint64_t b);
uint64_t __aeabi_dsub(uint64_t a, uint64_t b);
uint64_t __aeabi_drsub(uint64_t a, uint64_t b);
uint64_t __adddf3(uint64_t a, uint64_t b);
uint64_t __subdf3(uint64_t a, uint64_t b);
uint64_t __aeabi_i2d(int32_t v);
uint64_t __floatsidf(int32_t v);
uint64_t __aeabi_ui2d(uint32_t v);
uint64_t __floatunsidf(uint32_t v);
uint64_t __aeabi_l2d(int64_t v);
uint64_t __floatdidf(int64_t v);
uint64_t __aeabi_ul2d(uint64_t v);
uint64_t __floatundidf(uint64_t v);
uint64_t __aeabi_f2d(uint32_t f);
uint64_t __extendsfdf2(uint32_t f);

RSD_API uint64_t __aeabi_dadd(uint64_t a, uint64_t b) { return rsd_add(a, b); }
RSD_API uint64_t __aeabi_dsub(uint64_t a, uint64_t b) { return rsd_dsub(a, b); }
RSD_API uint64_t __aeabi_drsub(uint64_t a, uint64_t b) { return rsd_dsub(b, a); }
RSD_API uint64_t __adddf3(uint64_t a, uint64_t b) { return rsd_add(a, b); }
RSD_API uint64_t __subdf3(uint64_t a, uint64_t b) { return rsd_dsub(a, b); }
RSD_API uint64_t __aeabi_i2d(int32_t v) { return rsd_i2d(v); }
RSD_API uint64_t __floatsidf(int32_t v) { return rsd_i2d(v); }
RSD_API uint64_t __aeabi_ui2d(uint32_t v) { return rsd_ui2d(v); }
RSD_API uint64_t __floatunsidf(uint32_t v) { return rsd_ui2d(v); }
RSD_API uint64_t __aeabi_l2d(int64_t v) { return rsd_l2d(v); }
RSD_API uint64_t __floatdidf(int64_t v) { return rsd_l2d(v); }
RSD_API uint64_t __aeabi_ul2d(uint64_t v) { return rsd_ul2d(v); }
RSD_API uint64_t __floatundidf(uint64_t v) { return rsd_ul2d(v); }
RSD_API uint64_t __aeabi_f2d(uint32_t f) { return rsd_f2d(f); }
RSD_API uint64_t __extendsfdf2(uint32_t f) { return rsd_f2d(f); }
#endif
#endif /* ROVER_SOFTDOUBLE_C */

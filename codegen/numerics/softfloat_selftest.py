"""Arithmetic self-test of a Cortex-M target's double routines against the host, cached per toolchain.

Why: float64 firmware is bit-exact only if every basic operation of the target is correctly rounded
IEEE-754, and on the Cortex-M boards double arithmetic is in software (libgcc, or the toolkit's
``rover_softdouble.c``). libgcc's Thumb-2 ``__aeabi_dsub`` was found to misround (issue 25), and a
genome's own inputs rarely reach the few operand pairs where it does. So ``toolkit verify --board``
also runs this: a few hundred thousand operations (random, edge cases, and the exponent-gap sweeps
where the misrounding lives) compiled from one C file (``firmware_templates/numerics/
softfloat_selftest.c``) for the host (x86-64, IEEE in hardware) and for the board (run in
Unicorn), compared result by result. The outcome is cached under ``build/softfloat-selftest/``,
keyed by the cross compiler's version, the hash of its libgcc, the sources and the vectors, so it
runs once per toolchain.

Every NaN result equals every NaN result (as in the bit comparisons of ``verify``); differing NaN
payloads are counted separately (``nan_payload_differs``) for information.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import struct
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from codegen.targets import host
from codegen.targets.errors import TargetError
from codegen.templating import TEMPLATE_ROOT

SOURCE = TEMPLATE_ROOT / "numerics" / "softfloat_selftest.c"
OPS: tuple[str, ...] = ("dadd", "dsub", "dmul", "ddiv", "drsub", "dcmpeq", "dcmplt", "dcmple", "dcmpgt", "dcmpge",
                        "dcmpun", "d2iz", "d2uiz", "d2lz", "d2ulz", "i2d", "ui2d", "l2d", "ul2d", "f2d", "d2f")
_DOUBLE_RESULT = {"dadd", "dsub", "dmul", "ddiv", "drsub", "i2d", "ui2d", "l2d", "ul2d", "f2d"}
DEFAULT_COUNT = 300_000  # what verify runs (``ROVER_SELFTEST_COUNT`` overrides it, e.g. for quick CLI tests)
DEFAULT_SEED = 25
IN_BASE, OUT_BASE = 0x60000000, 0x70000000
M64 = (1 << 64) - 1
SIGN = 1 << 63
EXP = 0x7FF << 52
FRAC = (1 << 52) - 1

# The issue-25 pair: pm_exp(z) - 1.0 with exp(z) = 0x1.3b2d5d8ef8128p-33 (libgcc's M4 gives ...2b).
ISSUE25_PAIR = (float.fromhex("0x1.3b2d5d8ef8128p-33"), 1.0)
ISSUE25_RESULT = 0xBFEFFFFFFFEC4D2A


def _b(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def _f(b: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", b & M64))[0]


EDGE_DOUBLES: tuple[int, ...] = tuple(s | v for s in (0, SIGN) for v in (
    0, 1, FRAC, 1 << 52, (1 << 52) | 1, EXP - 1, EXP, EXP | 1, EXP | (1 << 51), EXP | FRAC, _b(1.0), _b(1.0) + 1,
    _b(1.0) - 1, _b(2.0), _b(0.5), _b(1.5), _b(3.0), _b(2.0**1023), _b(2.0**-1022), _b(2.0**-1074 * 3), _b(60.0),
    _b(math.pi), _b(math.e), _b(0.1), _b(1e-300), _b(1e300), _b(2.0**31), _b(2.0**32), _b(2.0**53), _b(2.0**63),
    _b(2.0**64)))


def gap_pairs(rng: random.Random, count: int, gaps: tuple[int, ...] = (32, 33, 34)) -> list[tuple[int, int]]:
    """(a, b) bit patterns with |a| at or next to a power of two and exponent(a) - exponent(b) in ``gaps``.

    Why there: a subtraction whose result drops below the power of two shifts left by one bit,
    and with a gap of 33 libgcc's Thumb-2 routine then rounds on the wrong bit (issue 25).
    """
    out = []
    for _ in range(count):
        e = rng.randint(-60, 60) if rng.random() < 0.8 else rng.randint(-1000, 1000)
        j = rng.choice((0, 0, 1, 2, 3, rng.randint(0, 1 << 20)))
        a = _b(2.0**e)
        a = a + j if rng.random() < 0.5 else a - j  # just above or just below 2^e
        g = rng.choice(gaps)
        eb = ((a >> 52) & 0x7FF) - g
        if eb < 1:
            continue
        b = (eb << 52) | rng.getrandbits(52)
        if rng.random() < 0.3:  # low bits of b that make the round and sticky bits differ
            b = (b & ~0xFFFFFFFF) | rng.choice((0, 1, 0x80000000, 0x7FFFFFFF, 0xFFFFFFFF, 0x40000000))
        sa, sb = rng.getrandbits(1) << 63, rng.getrandbits(1) << 63
        out.append((a | sa, b | sb) if rng.random() < 0.8 else (b | sb, a | sa))
    return out


def _rand_double(rng: random.Random) -> int:
    k = rng.random()
    if k < 0.45:  # moderate exponents: where the controllers compute
        return (rng.getrandbits(1) << 63) | ((1023 + rng.randint(-70, 70)) << 52) | rng.getrandbits(52)
    if k < 0.6:
        return rng.getrandbits(64)
    if k < 0.7:  # subnormal and tiny
        return (rng.getrandbits(1) << 63) | (rng.randint(0, 3) << 52) | rng.getrandbits(52)
    if k < 0.78:  # huge
        return (rng.getrandbits(1) << 63) | (rng.randint(2040, 2046) << 52) | rng.getrandbits(52)
    if k < 0.86:  # short mantissas (exact halves, ties)
        return (rng.getrandbits(1) << 63) | ((1023 + rng.randint(-40, 40)) << 52) | (rng.getrandbits(8) << 44)
    if k < 0.93:  # all-ones and near-all-ones mantissas
        return (rng.getrandbits(1) << 63) | ((1023 + rng.randint(-40, 40)) << 52) | (FRAC - rng.getrandbits(3))
    return rng.choice(EDGE_DOUBLES)


def _near(rng: random.Random, a: int, max_gap: int = 70) -> int:
    ea = (a >> 52) & 0x7FF
    eb = max(0, min(2046, ea - rng.randint(-max_gap, max_gap)))
    frac = rng.getrandbits(52) if rng.random() < 0.7 else rng.choice((0, FRAC, 1, 1 << 51, (1 << 51) - 1))
    return (rng.getrandbits(1) << 63) | (eb << 52) | frac


def _int_operand(rng: random.Random, bits: int, signed: bool) -> int:
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    k = rng.random()
    if k < 0.3:
        v = rng.choice((lo, hi, 0, 1, -1 if signed else 2, lo + 1, hi - 1, 1 << 53, (1 << 53) + 1, (1 << 24) + 1))
    elif k < 0.7:
        v = rng.getrandbits(rng.randint(1, bits - (1 if signed else 0)))
        v = -v if signed and rng.random() < 0.5 else v
    else:
        v = rng.randint(lo, hi)
    return max(lo, min(hi, v)) & M64


def _to_int_operand(rng: random.Random, bits: int, signed: bool) -> int:
    """A double whose truncation fits the C integer type (out-of-range conversion is undefined)."""
    lim = 2.0 ** (bits - 1) if signed else 2.0**bits
    k = rng.random()
    if k < 0.25:
        x = rng.choice((lim - 1.0, lim - 0.5, -lim, -lim + 0.5, 0.0, -0.0, 0.5, -0.5, 0.999999, 1.0, -0.999999,
                        2.0**52 + 0.5, 2.0**31 - 0.25, 4503599627370497.0, lim * (1 - 2.0**-53)))
        if not signed:
            x = abs(x)
    elif k < 0.6:
        x = rng.uniform(-lim if signed else 0.0, lim) * 2.0 ** -rng.randint(0, bits)
    else:
        x = rng.uniform(-1000.0 if signed else 0.0, 1000.0)
    while not ((-lim - 1.0 < x < lim) if signed else (-1.0 < x < lim)):
        x /= 2.0
    return _b(x)


def vectors(count: int = DEFAULT_COUNT, seed: int = DEFAULT_SEED) -> list[tuple[int, int, int]]:
    """``count`` (op index, a, b) records: edge cases first, then random and gap sweeps per op."""
    rng = random.Random(seed)
    idx = {name: i for i, name in enumerate(OPS)}
    recs: list[tuple[int, int, int]] = []
    a, b = (_b(x) for x in ISSUE25_PAIR)
    recs += [(idx["dsub"], a, b), (idx["dadd"], a, b ^ SIGN), (idx["drsub"], b, a)]
    binary = ("dadd", "dsub", "dmul", "ddiv", "drsub", "dcmpeq", "dcmplt", "dcmple", "dcmpgt", "dcmpge", "dcmpun")
    edges = [(idx[name], x, y) for name in binary for x in EDGE_DOUBLES for y in EDGE_DOUBLES]
    if len(edges) > count // 6:  # every pair of edge values per op when the run is big enough, else a sample
        edges = rng.sample(edges, count // 6)
    recs += edges
    weights = {"dadd": 12, "dsub": 12, "drsub": 2, "dmul": 10, "ddiv": 10, "dcmpeq": 2, "dcmplt": 2, "dcmple": 2,
               "dcmpgt": 2, "dcmpge": 2, "dcmpun": 1, "d2iz": 3, "d2uiz": 2, "d2lz": 2, "d2ulz": 2, "i2d": 2,
               "ui2d": 1, "l2d": 2, "ul2d": 2, "f2d": 2, "d2f": 3, "gap": 16}
    names = list(weights)
    cum = list(weights.values())
    gens: dict[str, Callable[[], tuple[int, int]]] = {
        "d2iz": lambda: (_to_int_operand(rng, 32, True), 0),
        "d2uiz": lambda: (_to_int_operand(rng, 32, False), 0),
        "d2lz": lambda: (_to_int_operand(rng, 64, True), 0),
        "d2ulz": lambda: (_to_int_operand(rng, 64, False), 0),
        "i2d": lambda: (_int_operand(rng, 32, True), 0),
        "ui2d": lambda: (_int_operand(rng, 32, False), 0),
        "l2d": lambda: (_int_operand(rng, 64, True), 0),
        "ul2d": lambda: (_int_operand(rng, 64, False), 0),
        "f2d": lambda: (rng.getrandbits(32), 0),
        "d2f": lambda: (_d2f_operand(rng), 0),
    }
    while len(recs) < count:
        name = rng.choices(names, cum)[0]
        if name == "gap":
            for x, y in gap_pairs(rng, 4):
                recs.append((idx[rng.choice(("dsub", "dadd", "drsub"))], x, y))
            continue
        if name in gens:
            x, y = gens[name]()
        elif name in ("dmul", "ddiv") and rng.random() < 0.3:  # results near overflow / underflow
            x, y = _rand_double(rng), _rand_double(rng)
            ex = rng.randint(1, 2046)
            r = rng.randint(-54, 2)  # the result's biased exponent lands near 2047 (overflow) or 0 (subnormal)
            if name == "dmul":  # biased exponent of x*y: ex + ey - 1023
                ey = rng.choice((2047 + 1023 - ex + r, 1023 - ex + r))
            else:  # of x/y: ex - ey + 1023
                ey = rng.choice((ex + 1023 - 2047 - r, ex + 1023 - r))
            x = (x & ~(0x7FF << 52)) | (ex << 52)
            y = (y & ~(0x7FF << 52)) | (max(0, min(2046, ey)) << 52)
        else:
            x = _rand_double(rng)
            y = _near(rng, x) if rng.random() < 0.6 else _rand_double(rng)
            if name.startswith("dcmp") and rng.random() < 0.3:
                y = x if rng.random() < 0.5 else x ^ SIGN if (x & ~SIGN) == 0 else x + rng.choice((1, -1))
        recs.append((idx[name], x & M64, y & M64))
    return recs[:count]


def _d2f_operand(rng: random.Random) -> int:
    k = rng.random()
    if k < 0.5:  # around the binary32 range: normal, subnormal, overflow, ties
        e = rng.choice((rng.randint(-160, 130), rng.randint(-150, -120), rng.randint(125, 130)))
        frac = rng.getrandbits(52)
        if rng.random() < 0.3:
            frac = (frac & ~((1 << 29) - 1)) | rng.choice((1 << 28, (1 << 28) + 1, (1 << 28) - 1, 0))
        return (rng.getrandbits(1) << 63) | ((1023 + e) << 52) | frac
    return _rand_double(rng)


def _same(op: str, h: int, t: int) -> tuple[bool, bool]:
    """(equal under the NaN rule, NaN payloads differ)."""
    if h == t:
        return True, False
    if op in _DOUBLE_RESULT:
        nan = (h & ~SIGN) > EXP and (t & ~SIGN) > EXP
        return nan, nan
    if op == "d2f":
        nan = (h & 0x7FFFFFFF) > 0x7F800000 and (t & 0x7FFFFFFF) > 0x7F800000
        return nan, nan
    return False, False


def _pack(recs: list[tuple[int, int, int]]) -> bytes:
    return struct.pack(f"<{3 * len(recs)}Q", *(w for r in recs for w in r))


def _host_cc() -> str:
    ccs = host.available_compilers()
    if not ccs:
        raise TargetError("the arithmetic self-test needs a host C compiler (gcc or clang) for the expected results")
    return ccs[0]


def host_results(recs: list[tuple[int, int, int]], cc: str | None = None) -> list[int]:
    """The self-test C built for the host (gcc, else clang) and run on ``recs``."""
    with tempfile.TemporaryDirectory(prefix="rover-selftest-host-") as tmp:
        exe = host.build({"selftest.c": SOURCE.read_text()}, ["selftest.c"], Path(tmp), cc=cc or _host_cc(),
                         opt="-O2")
        proc = subprocess.run([str(exe)], input=_pack(recs), capture_output=True, timeout=600)
        if proc.returncode != 0 or len(proc.stdout) != 8 * len(recs):
            raise TargetError(f"host self-test failed ({proc.returncode}): {proc.stderr[:300]!r}")
    return list(struct.unpack(f"<{len(recs)}Q", proc.stdout))


def build_target(board: str, out_dir: Path, *, softdouble: bool = True, opt: str = "-O2") -> Path:
    """The self-test ELF for ``board`` (startup, emulator memory map), with or without rover_softdouble.c."""
    from codegen.targets import cortex_m

    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "link.ld").write_text((TEMPLATE_ROOT / "boards" / "cortex_m" / "link.ld").read_text())
    flags = [*cortex_m.BOARD_FLAGS[board], *[f for f in cortex_m.COMMON_FLAGS if f != "-O2"], opt,
             "-DROVER_SELFTEST_MCU"]
    srcs = [str(SOURCE), str(TEMPLATE_ROOT / "boards" / "cortex_m" / "startup.c")]
    if softdouble:
        srcs.append(str(cortex_m.SOFTDOUBLE_SOURCE))
    elf = out_dir / "selftest.elf"
    cortex_m._run(["arm-none-eabi-gcc", *flags, "--specs=nano.specs", "--specs=nosys.specs", "-nostartfiles",
                   "-Wl,--gc-sections", "-T", str(out_dir / "link.ld"), *srcs, "-o", str(elf), "-lm"])
    return elf


def target_results(board: str, recs: list[tuple[int, int, int]], *, softdouble: bool = True,
                   opt: str = "-O2") -> list[int]:
    """The self-test C cross-compiled for ``board`` and run in Unicorn on ``recs``."""
    from unicorn import UcError
    from unicorn.arm_const import UC_ARM_REG_PC, UC_ARM_REG_SP

    from codegen.targets import cortex_m

    with tempfile.TemporaryDirectory(prefix=f"rover-selftest-{board}-") as tmp:
        elf = build_target(board, Path(tmp), softdouble=softdouble, opt=opt)
        b = cortex_m.Build(board, elf, cortex_m.Footprint(0, 0, 0), cortex_m.Footprint(0, 0, 0),
                           cortex_m._symbols(elf), "double", softdouble)
        uc = cortex_m._new_uc(b)
    blob = struct.pack("<Q", len(recs)) + _pack(recs)
    page = 0xFFFF
    uc.mem_map(IN_BASE, (len(blob) + page) & ~page)
    uc.mem_map(OUT_BASE, (8 * len(recs) + page) & ~page)
    uc.mem_write(IN_BASE, blob)
    uc.reg_write(UC_ARM_REG_SP, b.symbols["_estack"][0])
    done = b.symbols["harness_done"][0] & ~1
    try:
        uc.emu_start(b.symbols["Reset_Handler"][0] | 1, done, count=4000 * len(recs) + 100_000)
    except UcError as exc:
        raise TargetError(f"self-test: Unicorn fault at pc=0x{uc.reg_read(UC_ARM_REG_PC):08x}: {exc}") from exc
    if uc.reg_read(UC_ARM_REG_PC) != done:
        raise TargetError("self-test: emulation did not reach harness_done")
    return list(struct.unpack(f"<{len(recs)}Q", bytes(uc.mem_read(OUT_BASE, 8 * len(recs)))))


def compare(recs: list[tuple[int, int, int]], want: list[int], got: list[int], keep: int = 3) -> dict[str, Any]:
    """Per-op counts of operations, wrong results and differing NaN payloads, with the first wrong ones."""
    per: dict[str, dict[str, Any]] = {name: {"count": 0, "wrong": 0, "nan_payload_differs": 0, "first": []}
                                      for name in OPS}
    for (op, a, b), h, t in zip(recs, want, got, strict=True):
        name = OPS[op]
        row = per[name]
        row["count"] += 1
        ok, nan = _same(name, h, t)
        row["nan_payload_differs"] += nan
        if not ok:
            row["wrong"] += 1
            if len(row["first"]) < keep:
                row["first"].append({"a": f"{a:016x}", "b": f"{b:016x}", "host": f"{h:016x}", "target": f"{t:016x}"})
    return {"ops": len(recs), "wrong": sum(r["wrong"] for r in per.values()),
            "nan_payload_differs": sum(r["nan_payload_differs"] for r in per.values()), "per_op": per}


def run_selftest(board: str, count: int = DEFAULT_COUNT, seed: int = DEFAULT_SEED, *, softdouble: bool = True,
                 opt: str = "-O2") -> dict[str, Any]:
    """Build and run the self-test on the host and on ``board`` (no cache)."""
    recs = vectors(count, seed)
    res = compare(recs, host_results(recs), target_results(board, recs, softdouble=softdouble, opt=opt))
    res.update({"board": board, "softdouble": softdouble, "opt": opt, "seed": seed})
    return res


def cache_dir() -> Path:
    """``$ROVER_SELFTEST_CACHE``, else ``build/softfloat-selftest`` at the repository root."""
    env = os.environ.get("ROVER_SELFTEST_CACHE")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "build" / "softfloat-selftest"


def cache_key(board: str, count: int, seed: int, softdouble: bool, opt: str) -> str:
    """Hash of what decides the outcome: toolchain (version, libgcc), host compiler, sources, vectors."""
    from codegen.targets import cortex_m

    h = hashlib.sha256()
    parts = [cortex_m.toolchain_id(board), host_compiler_id(), board, opt, str(count), str(seed), str(softdouble),
             " ".join(cortex_m.BOARD_FLAGS[board]), " ".join(cortex_m.COMMON_FLAGS)]
    for p in (SOURCE, Path(__file__), TEMPLATE_ROOT / "boards" / "cortex_m" / "startup.c",
              *([cortex_m.SOFTDOUBLE_SOURCE] if softdouble else [])):
        parts.append(hashlib.sha256(p.read_bytes()).hexdigest())
    h.update("\0".join(parts).encode())
    return h.hexdigest()[:24]


def host_compiler_id() -> str:
    """The host compiler's version line: the expected results come from it, so it is part of the key."""
    from codegen.verify import compiler_version

    return compiler_version(_host_cc())


def cached_selftest(board: str, count: int = DEFAULT_COUNT, seed: int = DEFAULT_SEED, *,
                    softdouble: bool | None = None, opt: str = "-O2", log: Callable[[str], None] | None = None
                    ) -> dict[str, Any]:
    """``run_selftest`` once per toolchain and sources: the result is kept in ``cache_dir()``.

    ``softdouble`` None follows ``cortex_m.softdouble_default()`` (``ROVER_LIBGCC_DOUBLE``).
    """
    from codegen.targets import cortex_m

    sd = cortex_m.softdouble_default() if softdouble is None else softdouble
    if count == DEFAULT_COUNT and os.environ.get("ROVER_SELFTEST_COUNT", "").isdigit():
        count = max(int(os.environ["ROVER_SELFTEST_COUNT"]), 100)
    key = cache_key(board, count, seed, sd, opt)
    path = cache_dir() / f"{board}-{key}.json"
    if path.is_file():
        try:
            res = json.loads(path.read_text())
            res["cached"] = str(path)
            return res
        except (OSError, ValueError):
            pass
    if log:
        log(f"{board}: arithmetic self-test of the double routines ({count} operations vs the host; "
            "once per toolchain, then cached)")
    res = run_selftest(board, count, seed, softdouble=sd, opt=opt)
    res["toolchain"] = cortex_m.toolchain_id(board)
    res["key"] = key
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(res, indent=1) + "\n")
        tmp.replace(path)
    except OSError:
        pass  # an unwritable cache only costs the next run the same minute
    res["cached"] = None
    return res


def summary(res: dict[str, Any]) -> str:
    """One line: wrong results per routine (only the routines with any)."""
    bad = {k: v["wrong"] for k, v in res["per_op"].items() if v["wrong"]}
    if not bad:
        return f"{res['ops']} operations, 0 wrong"
    worst = next(v["first"][0] for v in res["per_op"].values() if v["wrong"])
    return (f"{res['wrong']} of {res['ops']} operations wrong (" + ", ".join(f"{k} {n}" for k, n in bad.items())
            + f"; e.g. a={worst['a']} b={worst['b']}: host {worst['host']}, target {worst['target']})")


if __name__ == "__main__":  # python -m codegen.numerics.softfloat_selftest [N]: the table of docs/numerics.md
    import sys

    n = int(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT_COUNT
    for brd in ("cortex-m4", "cortex-m0"):
        for sdv in (False, True):
            r = run_selftest(brd, n, softdouble=sdv)
            print(brd, "rover_softdouble" if sdv else "libgcc", summary(r))
            for k, v in r["per_op"].items():
                if v["wrong"] or v["nan_payload_differs"]:
                    print(f"    {k}: {v['count']} ops, {v['wrong']} wrong, {v['nan_payload_differs']} NaN payloads")
